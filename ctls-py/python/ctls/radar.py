"""Passive-radar localisation with bias registration: one receiver, M
illuminators, P targets, azimuths and bistatic range sums with unknown
biases (the seed paper's problem and version 2 of the contract: 3D,
missing detections, tracks, references, geodetic frames, robust losses).

Cases and results are the command line's JSON documents as dicts (see
``docs/cli.md``); every number is the one ``ctls-radar locate`` writes, to
the last bit.
"""

import gc
import json
from typing import Any, Dict, List, Mapping, Optional, Sequence, Union


from . import _native
import numpy as np

from ._arrays import float_array

Case = Union[Mapping[str, Any], str, bytes]
"""A case: a dict in the command line's input format (NumPy arrays and
scalars allowed in it), or its JSON text."""


def option_defaults() -> Dict[str, Dict[str, Any]]:
    """Every keyword option of :func:`locate` and :func:`simulate` with its
    default: ``{"locate": {...}, "simulate": {...}}``. They are the command
    line's options (``--loss-scale`` is ``loss_scale``), read from the one
    declaration the command line also reads."""
    return _native.option_defaults()


def locate(case: Case, **options: Any) -> Dict[str, Any]:
    """Estimates one case's positions and biases (``ctls-radar locate``).

    ``case`` is a dict in the command line's input format (or its JSON
    text). The options are the command line's, with underscores (see
    :func:`option_defaults`): ``estimator`` is ``"default"`` (the paper's
    pipeline then the exact-model ML refinement), ``"pipeline"`` or
    ``"ml"``; ``doa_form`` ``"robust"`` or ``"tan"``; ``weighting``
    ``"ml"`` or ``"frobenius"``; ``refinement`` ``"dependent-ls"`` or
    ``"eliminate-range"``; ``paper`` the paper as printed; ``fallback``
    the azimuth-ray restart; ``allow_ambiguous`` answers for a target with
    a near mirror image; ``loss`` ``"linear"``, ``"huber"`` or
    ``"cauchy"`` with ``loss_scale`` in sigma; ``residuals`` adds the
    whitened residuals. An unknown option or value is a ``ValueError``.

    Returns the result dict. ``result["diagnostics"]["converged"]`` false
    is a result, not an exception. Raises ``ValueError`` (the command
    line's message) for an invalid case and :class:`ctls.NotIdentifiable`
    for one that does not determine its answer.
    """
    return _native.locate(case, **options)


def locate_batch(cases: Sequence[Case], jobs: Optional[int] = None, **options: Any) -> List[Dict[str, Any]]:
    """Solves many cases in parallel (``ctls-radar locate --batch``).

    The cases are solved on ``jobs`` threads (default: all cores; each
    case on one thread) with the GIL released; the results come back in
    input order. A case that cannot be solved gives ``{"error": message}``
    in its place and the others are solved. The options are those of
    :func:`locate`.
    """
    # The results hold no cycles: the cyclic collector, which would
    # traverse every object made so far each few hundred allocations, is
    # paused while they are built.
    paused = gc.isenabled()
    gc.disable()
    try:
        return _native.locate_batch(cases, jobs, **options)
    finally:
        if paused:
            gc.enable()


def simulate(**options: Any) -> Dict[str, Any]:
    """One seeded noisy case of a scenario, as ``ctls-radar simulate``
    writes it (a valid :func:`locate` input).

    The options are the command line's, with underscores (see
    :func:`option_defaults`): ``scenario`` (``"paper"``, the paper's
    section 4, or ``"random"``), ``seed``, ``truth`` (adds the ``truth``
    field :func:`crlb` reads), ``azimuth_std`` (rad), ``tdoa_std`` (s),
    ``transmitters``, ``targets``, ``ranges``, ``dim`` (2 or 3),
    ``elevation_std``, ``no_elevation``, ``no_azimuth``, ``altitude``
    (``"none"``, ``"exact"``, ``"measured"``), ``altitude_std``,
    ``missing_rate``, ``noise_spread``, ``coplanar``, ``scans``,
    ``interval``, ``references``, ``reference_std``, ``ghost_rate``,
    ``geodetic`` ((lat, lon, h) of the receiver), ``degrees``,
    ``compass``.
    """
    if options.get("geodetic") is not None:
        options["geodetic"] = [float(v) for v in options["geodetic"]]
    return json.loads(_native.simulate(**options))


def crlb(case_with_truth: Case) -> Dict[str, Any]:
    """The Cramér–Rao bound of a case at its truth (``ctls-radar crlb``).

    The case must carry the ``truth`` field ``simulate(truth=True)``
    writes. Returns ``{"targets": [{"id", "covariance", "position_rms"}],
    "range_bias_std", "azimuth_bias_std"[, "elevation_bias_std"]}`` in the
    case's frame and angle unit.
    """
    return _native.crlb(case_with_truth)


def locate_arrays(
    receiver: Any,
    transmitters: Any,
    azimuth: Any,
    bistatic_range: Any,
    *,
    azimuth_std: float,
    range_std: float,
    azimuth_bias: str = "per_target",
    range_bias: str = "per_transmitter",
    **options: Any,
) -> Dict[str, Any]:
    """A planar case from arrays, solved without JSON: for large P.

    ``receiver`` has shape (2,), ``transmitters`` (M, 2), ``azimuth`` (P,)
    in rad counter-clockwise from +x, ``bistatic_range`` (P, M) range sums
    in m (from delays: ``c * tdoa + |q_m - receiver|``); ``azimuth_std``
    (rad) and ``range_std`` (m) are the noise levels; ``azimuth_bias`` is
    ``"per_target"``, ``"common"`` or ``"none"``, ``range_bias``
    ``"per_transmitter"`` or ``"none"``. The estimator options are those
    of :func:`locate`.

    Returns NumPy arrays ``positions`` (P, 2), ``covariance`` (P, 2, 2),
    ``azimuth_bias`` (P,), ``range_bias`` (M,), ``azimuth_bias_std``,
    ``range_bias_std``, and ``converged``, ``iterations``, ``cost``,
    ``degrees_of_freedom``, ``estimator``: the numbers :func:`locate`
    returns for the same case.
    """
    r = float_array("receiver", receiver, (2,))
    q = float_array("transmitters", transmitters, (None, 2))
    a = float_array("azimuth", azimuth, (None,))
    u = float_array("bistatic_range", bistatic_range, (a.shape[0], q.shape[0]))
    return _native.locate_arrays(
        r,
        q,
        a,
        u,
        float(azimuth_std),
        float(range_std),
        azimuth_bias=azimuth_bias,
        range_bias=range_bias,
        **options,
    )


def case_arrays(case: Mapping[str, Any]) -> Dict[str, Any]:
    """A planar version-1 case (dict) as the keyword arguments of
    :func:`locate_arrays`: ``receiver``, ``transmitters``, ``azimuth``,
    ``bistatic_range``, ``azimuth_std``, ``range_std`` and the bias model.
    Delays become range sums ``c * tdoa + |q_m - receiver|`` (to rounding,
    as the command line converts them)."""
    receiver = np.asarray(case.get("receiver", [0.0, 0.0]), dtype=float)
    transmitters = np.asarray(case["transmitters"], dtype=float)
    targets = case["targets"]
    noise = case["noise"]
    out: Dict[str, Any] = dict(
        receiver=receiver,
        transmitters=transmitters,
        azimuth=np.array([t["azimuth"] for t in targets], dtype=float),
        azimuth_std=float(noise["azimuth_std"]),
    )
    if all("bistatic_range" in t for t in targets):
        out["bistatic_range"] = np.array([t["bistatic_range"] for t in targets], dtype=float)
        out["range_std"] = float(noise["bistatic_range_std"])
    else:
        c = float(case.get("speed_of_light", 299_792_458.0))
        baseline = np.hypot(*(transmitters - receiver).T)
        out["bistatic_range"] = c * np.array([t["tdoa"] for t in targets], dtype=float) + baseline
        out["range_std"] = c * float(noise["tdoa_std"])
    model = case.get("bias_model", {})
    out["azimuth_bias"] = model.get("azimuth", "per_target")
    out["range_bias"] = model.get("range", "per_transmitter")
    return out


__all__ = ["Case", "case_arrays", "crlb", "locate", "locate_arrays", "locate_batch", "simulate"]
