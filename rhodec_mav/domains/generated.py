"""The MADP distribution's generated problems by name: box pushing and fire fighting.

``generated_model("fireFighting_2_4_3_pos")`` is :func:`~rhodec_mav.domains.fire_fighting.
fire_fighting` (2 agents, 4 houses, 3 levels, positions in the state) and
``generated_model("boxPushing")`` is :func:`~rhodec_mav.domains.box_pushing.box_pushing`, so
``rhodec-gcs solve NAME`` and ``rhodec-gcs export NAME OUT.dpomdp`` work on them without a
file (the names are parsed in :mod:`rhodec_mav.domains.benchmark_index`, which stays light).
"""

from __future__ import annotations

from rhodec_mav.domains.benchmark_index import GENERATED, generated_spec
from rhodec_mav.model import ModelError, RhoDecPOMDP

__all__ = ["generated_model"]


def generated_model(name: str) -> RhoDecPOMDP:
    """The generated problem ``name`` (:data:`~rhodec_mav.domains.benchmark_index.GENERATED`,
    case-insensitive) as a model named by its MADP file name.

    Parameters
    ----------
    name:
        ``boxPushing``, ``boxPushing_sz``, ``fireFighting_N_H_F``, ``fireFighting_N_H_F_pos``
        or ``fireFightingGraph_N_H_F``.

    Raises :class:`~rhodec_mav.model.ModelError` for an unknown name or a size the builder
    refuses (one line, naming the problem).
    """
    try:
        spec = generated_spec(name)
    except ValueError as exc:
        raise ModelError(str(exc)) from None
    if spec is None:
        raise ModelError(f"unknown generated problem {name!r}; known: {', '.join(GENERATED)}")
    if spec.kind == "boxPushing":
        from rhodec_mav.domains.box_pushing import box_pushing

        return box_pushing(reading=str(spec.flags["reading"]), name=spec.name)
    from rhodec_mav.domains.fire_fighting import fire_fighting

    try:
        return fire_fighting(*spec.sizes, positions=bool(spec.flags["positions"]),
                             graph=bool(spec.flags["graph"]), name=spec.name)
    except ModelError as exc:
        raise ModelError(f"{spec.name}: {exc}") from None
