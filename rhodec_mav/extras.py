"""Optional dependencies (pip extras) and the one-line error when one is missing.

``pip install rhodec-mav`` installs what an onboard agent needs (numpy, pymavlink,
eclipse-zenoh). The rest are extras::

    [mavsdk]       mavsdk        the MAVSDK payload backend (rhodec-agent --backend mavsdk)
    [gcs]          filterpy      the ground station's Kalman filter (sector-tracking missions)
    [experiments]  matplotlib, scipy   the paper's figures and tables (rhodec-gcs experiment)
    [secure]       cryptography  the zenoh TLS demo configuration (rhodec_mav.runtime.secure)
    [dask]         dask, distributed   experiment sweeps on a Dask cluster (--executor dask)
    [all]          all of the above

Modules that a base command imports load these packages lazily through
:func:`require_extra`, which raises :class:`MissingExtra` (a user error: the command line
prints its message in one line and exits with status 2).
"""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["EXTRAS", "MissingExtra", "require_extra"]

#: extra → the top-level modules it provides.
EXTRAS: dict[str, tuple[str, ...]] = {
    "mavsdk": ("mavsdk",),
    "gcs": ("filterpy", "threadpoolctl"),
    "experiments": ("matplotlib", "scipy"),
    "secure": ("cryptography",),
    "dask": ("dask", "distributed"),
}


class MissingExtra(ImportError):
    """An optional dependency is not installed; the message names the extra to install."""

    def __init__(self, extra: str, module: str, what: str | None = None) -> None:
        self.extra = extra
        self.module_name = module
        needs = f"{what} needs" if what else "this needs"
        super().__init__(
            f"{needs} the '{extra}' extra ({module.split('.')[0]} is not installed): "
            f"pip install 'rhodec-mav[{extra}]'"
        )


def require_extra(extra: str, module: str, what: str | None = None) -> ModuleType:
    """Import ``module`` (e.g. ``"filterpy.kalman"``) from the optional ``extra``.

    Parameters
    ----------
    extra:
        The pip extra that provides it (a key of :data:`EXTRAS`).
    module:
        The module to import and return.
    what:
        What needs it, for the message (e.g. ``"experiment fig2"``).

    Raises :class:`MissingExtra` when the module's top-level package is missing; any other
    import error (a broken installation) propagates unchanged.
    """
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        top = module.split(".")[0]
        if exc.name is not None and (exc.name == top or module.startswith(exc.name + ".")):
            raise MissingExtra(extra, module, what) from None
        raise
