"""The compiled kernels of the ``.dpomdp`` reader (``_dpomdp_kernels.c``), when the install
built them: :data:`KERNELS` is then that module, else None.

They are optional. ``setup.py`` builds them where a C compiler is found, and the reader
gives the same answers without them (its numpy paths). Callers read ``KERNELS`` at call
time (``dpomdp_kernels.KERNELS``), so a test can set it to None to run the numpy path.

* ``number_lines`` converts lines of numbers
  (:class:`.dpomdp_numbers.CompiledNumberLines`). The numpy path makes ~15 passes over
  every token; on a 0.6 MB matrix file that was 40 % of the read.
* ``word_codes`` codes uint64 keys (:func:`.dpomdp_keys._hashed_codes`). The numpy path's
  sampled small tables cost a few numpy calls per level and key set; on MADP's Mars file
  they were a sixth of the read.
"""

from __future__ import annotations

from types import ModuleType

KERNELS: ModuleType | None
try:
    from rhodec_mav.domains import _dpomdp_kernels as KERNELS
except ImportError:  # pragma: no cover - an install without a C compiler
    KERNELS = None
