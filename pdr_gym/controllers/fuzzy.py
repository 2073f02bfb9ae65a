"""The paper's Mamdani fuzzy baseline (section 5), evaluated exactly and in batch.

One independent single-input, single-output Mamdani controller per prismatic
joint. The scikit-fuzzy model it reproduces (the reference, slow) is in
:mod:`pdr_gym.controllers.fuzzy_skfuzzy`; this module evaluates the same
inference analytically, vectorised over any batch of shape ``(..., 3)``.

Input
-----
The joint position error ``e = d_ref - d`` in **centimetres** (the paper's unit;
the metre-to-centimetre conversion is :func:`pdr_gym.units.m_to_cm`), universe of
discourse ``[-47, 47]`` cm, five sets per joint:

=====  ==========  ==============================================
set    shape       breakpoints (cm)
=====  ==========  ==============================================
NLI    trapezoid   ``[-47, -47, -2, -1]``
NSI    triangle    ``[-2, -1, 0]``
IZ     triangle    ``[-0.2, 0, 0.2]`` (joints 1, 2), ``[-0.3, 0, 0.3]`` (joint 3)
PSI    triangle    ``[0, 1, 2]``
PLI    trapezoid   ``[1, 2, 47, 47]``
=====  ==========  ==============================================

Errata of the paper applied here:

* The paper prints NLI as ``[-47 -47 -2 1]``. That breaks the mirror symmetry
  with PLI ``[1 2 47 47]`` (and would make NLI overlap IZ and PSI); we use
  ``[-47 -47 -2 -1]``.
* The paper lists "Positive Small Input" twice; one of the two is the Negative
  Small Input NSI ``[-2 -1 0]``.

Input beyond the universe is **clipped** to ``[-47, 47]`` cm before fuzzification
(an error of 60 cm is treated as 47 cm). That is what scikit-fuzzy's
``ControlSystemSimulation`` does with its default ``clip_to_bounds=True`` (its
``interp_membership`` itself would return membership 0 outside the universe).
Input membership is the piecewise-linear interpolation of the sets, exactly as
scikit-fuzzy's ``interp_membership`` (``np.interp``) evaluates them on a universe
that contains every breakpoint. A vertical edge (``a == b`` or ``c == d``) is a
step: membership 1 from the breakpoint inwards. NaN input gives NaN output.

Output
------
Universe ``[-47, 47]``, five triangles NLO ``[-47 -47 -46]``, NSO
``[-24.5 -23.5 -22.5]``, OZ ``[-0.5 0 0.5]``, PSO ``[22.5 23.5 24.5]``, PLO
``[46 47 47]``; rules NLI->NLO, NSI->NSO, IZ->OZ, PSI->PSO, PLI->PLO; min
implication, max aggregation, centroid defuzzification. The default centroid is
the **exact** centroid of the aggregate set (below). The paper simulated in
MATLAB/Simulink, whose Mamdani inference (Fuzzy Logic Toolbox) does not: it
samples the output universe at ``NumSamplePoints = 101`` points and takes the
mean of those sample points weighted by their membership; ``output_samples=101``
reproduces that (see *Sampled centroid*).

**What the output drives** is not stated by the paper, which labels it cm. In
pdr-gym it is the carriage actuator force: one output unit is ``output_gain``
newtons (default 1.0 N per output unit), so ``Q = output_gain * u`` N.
Saturation is the plant's business.

**No rule fires** (all five cut levels zero, so the aggregate set is empty and
its centroid undefined): the output is defined as 0. With the paper's
(corrected) sets some rule fires for every input, but user-supplied sets may
leave gaps. scikit-fuzzy raises or drops the output there; see the reference.

Exact evaluation
----------------
Rule ``k`` clips output triangle ``k`` at the cut level ``h_k`` (the membership
of ``e`` in input set ``k``). The output triangles do not overlap, so the max
aggregate is the disjoint union of the clipped triangles, and its centroid is
``sum_k area_k x_k / sum_k area_k``. For a triangle ``[a, b, c]`` with left and
right widths ``L = b - a``, ``R = c - b`` and full area ``A0 = (L + R) / 2``,
the clipped triangle is the full one minus the similar top triangle of height
``1 - h``::

    area_k   = A0 h (2 - h)
    moment_k = A0 [ b h (2 - h) + (R - L)/3 * h (3 - 3h + h^2) ]

which holds for the right-angled NLO (``L = 0``) and PLO (``R = 0``) as well.
scikit-fuzzy computes the same quantity on an upsampled grid (it inserts the
cut-level crossing points, ``_interp_universe_fast``, and integrates each
piecewise-linear segment as a trapezoid in ``skfuzzy.defuzzify.centroid``), so
the two agree to rounding (~1e-12 output units).

The math lives in the pure function :func:`mamdani_output`, whose parameters are
plain float64 arrays (:func:`input_coefficients`, :func:`output_coefficients`).

Sampled centroid (MATLAB's)
---------------------------
With ``output_samples = N`` the aggregate is evaluated only at the ``N`` points
``x_i = lo + i (hi - lo)/(N - 1)``, ``i = 0 .. N-1``, and the output is
``sum_i x_i mu(x_i) / sum_i mu(x_i)`` with ``mu(x_i) = max_k min(h_k, T_k(x_i))``:
what MATLAB's Fuzzy Logic Toolbox computes for a Mamdani FIS with centroid
defuzzification (``evalfis`` / ``evalfisOptions('NumSamplePoints', 101)``, the
Fuzzy Logic Controller block's 101 output samples; the toolbox's C evaluator
forms ``x_i`` the same way). ``T_k`` is the triangle with MATLAB's and
scikit-fuzzy's ``trimf`` semantics (0 at ``a`` and ``c``, 1 at ``b``). On
``[-47, 47]`` the step is 0.94, so the narrow output triangles are seen by one
to three samples each (OZ by its apex alone) and the output is not the exact
centroid: on the paper trajectory the per-joint RMSE is 1.098 / 1.110 / 1.533 mm
against 1.030 / 1.048 / 1.340 mm exact. The evaluation (:func:`mamdani_output_sampled`)
keeps only the samples where some output triangle is nonzero
(:func:`sample_coefficients`). No rule firing gives 0 as before (MATLAB returns
the middle of the output range, also 0 for the default universe).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pdr_gym.config import check_keys, load_yaml
from pdr_gym.controllers.base import Controller, KernelForm
from pdr_gym.errors import ConfigError
from pdr_gym.units import m_to_cm

__all__ = [
    "FuzzyController",
    "mamdani_output",
    "mamdani_output_sampled",
    "sample_coefficients",
    "validate_output_samples",
    "input_coefficients",
    "output_coefficients",
    "validate_fuzzy_params",
    "INPUT_SET_NAMES",
    "OUTPUT_SET_NAMES",
    "DEFAULT_UNIVERSE_CM",
    "DEFAULT_INPUT_SETS",
    "DEFAULT_OUTPUT_SETS",
    "DEFAULT_INPUT_PARAMS",
    "DEFAULT_OUTPUT_PARAMS",
    "DEFAULT_IN_COEF",
    "DEFAULT_OUT_COEF",
]

Array = NDArray[np.float64]

#: Input set names, in rule order (rule k: input set k -> output set k).
INPUT_SET_NAMES: tuple[str, ...] = ("NLI", "NSI", "IZ", "PSI", "PLI")
#: Output set names, in rule order.
OUTPUT_SET_NAMES: tuple[str, ...] = ("NLO", "NSO", "OZ", "PSO", "PLO")
#: Number of breakpoints of each input set (trapezoid 4, triangle 3).
INPUT_SET_SIZES: dict[str, int] = {"NLI": 4, "NSI": 3, "IZ": 3, "PSI": 3, "PLI": 4}

#: Universe of discourse of input and output, cm (input) / output units (output).
DEFAULT_UNIVERSE_CM: tuple[float, float] = (-47.0, 47.0)

#: Paper section 5 input sets, cm (NLI corrected, see the module docstring).
#: A flat list is shared by the three joints; a list of three lists is per joint.
DEFAULT_INPUT_SETS: dict[str, list[Any]] = {
    "NLI": [-47.0, -47.0, -2.0, -1.0],
    "NSI": [-2.0, -1.0, 0.0],
    "IZ": [[-0.2, 0.0, 0.2], [-0.2, 0.0, 0.2], [-0.3, 0.0, 0.3]],
    "PSI": [0.0, 1.0, 2.0],
    "PLI": [1.0, 2.0, 47.0, 47.0],
}

#: Paper section 5 output sets (triangles), output units (1 unit = output_gain N).
DEFAULT_OUTPUT_SETS: dict[str, list[Any]] = {
    "NLO": [-47.0, -47.0, -46.0],
    "NSO": [-24.5, -23.5, -22.5],
    "OZ": [-0.5, 0.0, 0.5],
    "PSO": [22.5, 23.5, 24.5],
    "PLO": [46.0, 47.0, 47.0],
}

#: Default output gain, N per output unit.
DEFAULT_OUTPUT_GAIN: float = 1.0

#: Slope used for a vertical edge (a == b or c == d): a step at the breakpoint.
_VERTICAL_SLOPE: float = 1e20


def _as_sets(
    value: Mapping[str, ArrayLike] | None,
    names: tuple[str, ...],
    sizes: Mapping[str, int],
    defaults: Mapping[str, Any],
    where: str,
) -> dict[str, Array]:
    """Parse a mapping of set name -> breakpoints (shared or per joint) into (3, n) arrays."""
    if value is None:
        value = {}
    if not isinstance(value, Mapping):
        raise ConfigError(
            f"{where} must be a mapping of set name to breakpoints (keys {', '.join(names)}), "
            f"got {type(value).__name__} {value!r}"
        )
    check_keys(value.keys(), names, where)
    out: dict[str, Array] = {}
    for name in names:
        raw = value.get(name, defaults[name])
        n = sizes[name]
        kind = "trapezoid [a, b, c, d]" if n == 4 else "triangle [a, b, c]"
        try:
            arr = np.asarray(raw, dtype=np.float64)
        except (TypeError, ValueError):
            raise ConfigError(
                f"{where}[{name!r}] must be a {kind} (cm) or three of them (one per joint), got {raw!r}"
            ) from None
        if arr.shape == (n,):
            arr = np.broadcast_to(arr, (3, n)).copy()
        if arr.shape != (3, n):
            raise ConfigError(
                f"{where}[{name!r}] must be a {kind} (cm) or three of them (one per joint), "
                f"got {raw!r} (shape {np.shape(arr)})"
            )
        out[name] = arr
    return out


def validate_fuzzy_params(
    input_sets: Mapping[str, ArrayLike] | None = None,
    output_sets: Mapping[str, ArrayLike] | None = None,
    universe: ArrayLike = DEFAULT_UNIVERSE_CM,
    output_gain: float = DEFAULT_OUTPUT_GAIN,
    where: str = "FuzzyController",
) -> tuple[Array, Array, Array, float]:
    """Validate the fuzzy controller's parameters and return them as plain arrays.

    Args:
        input_sets: set name (``NLI``, ``NSI``, ``IZ``, ``PSI``, ``PLI``) -> breakpoints
            in cm, one list shared by all joints or three lists (joints 1, 2, 3).
            Missing names keep the paper's defaults.
        output_sets: set name (``NLO`` ... ``PLO``) -> triangle ``[a, b, c]`` in output
            units, shared or per joint. Missing names keep the defaults.
        universe: ``[lo, hi]`` universe of input (cm) and output (output units).
        output_gain: newtons per output unit, finite and > 0.
        where: name used in error messages.

    Returns:
        ``(universe (2,), input_params (3, 5, 4), output_params (3, 5, 3), output_gain)``;
        input triangles ``[a, b, c]`` are stored as trapezoids ``[a, b, b, c]``.

    Raises:
        ConfigError: naming the parameter, its value and what is allowed.
    """
    try:
        uni = np.asarray(universe, dtype=np.float64)
    except (TypeError, ValueError):
        uni = np.asarray([np.nan])
    if uni.shape != (2,) or not np.all(np.isfinite(uni)) or not uni[0] < uni[1]:
        raise ConfigError(f"{where}.universe must be [lo, hi] with finite lo < hi (cm), got {universe!r}")
    lo, hi = float(uni[0]), float(uni[1])

    try:
        gain = float(output_gain)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        gain = float("nan")
    if isinstance(output_gain, bool) or not (np.isfinite(gain) and gain > 0.0):
        raise ConfigError(
            f"{where}.output_gain must be a finite number > 0 (N per output unit), got {output_gain!r}"
        )

    ins = _as_sets(input_sets, INPUT_SET_NAMES, INPUT_SET_SIZES, DEFAULT_INPUT_SETS, f"{where}.input_sets")
    outs = _as_sets(
        output_sets, OUTPUT_SET_NAMES, dict.fromkeys(OUTPUT_SET_NAMES, 3), DEFAULT_OUTPUT_SETS,
        f"{where}.output_sets",
    )

    in_params = np.empty((3, 5, 4))
    for k, name in enumerate(INPUT_SET_NAMES):
        arr = ins[name]
        for j in range(3):
            p = arr[j]
            label = f"{where}.input_sets[{name!r}] (joint {j + 1})"
            if not np.all(np.isfinite(p)) or np.any(np.diff(p) < 0.0) or not p[0] < p[-1]:
                raise ConfigError(
                    f"{label} must be finite, nondecreasing breakpoints with first < last (cm), "
                    f"got {p.tolist()}"
                )
            if p[0] < lo or p[-1] > hi:
                raise ConfigError(f"{label} must lie within the universe [{lo}, {hi}] cm, got {p.tolist()}")
            in_params[j, k] = p if p.size == 4 else (p[0], p[1], p[1], p[2])

    out_params = np.empty((3, 5, 3))
    for k, name in enumerate(OUTPUT_SET_NAMES):
        arr = outs[name]
        for j in range(3):
            p = arr[j]
            label = f"{where}.output_sets[{name!r}] (joint {j + 1})"
            if not np.all(np.isfinite(p)) or np.any(np.diff(p) < 0.0) or not p[0] < p[-1]:
                raise ConfigError(
                    f"{label} must be a finite triangle [a, b, c] with a <= b <= c and a < c, got {p.tolist()}"
                )
            if p[0] < lo or p[-1] > hi:
                raise ConfigError(f"{label} must lie within the universe [{lo}, {hi}], got {p.tolist()}")
            out_params[j, k] = p
    for j in range(3):
        for k in range(4):
            if out_params[j, k, 2] > out_params[j, k + 1, 0]:
                raise ConfigError(
                    f"{where}.output_sets must be ordered {' < '.join(OUTPUT_SET_NAMES)} and must not "
                    f"overlap (the exact centroid needs disjoint sets), but for joint {j + 1} "
                    f"{OUTPUT_SET_NAMES[k]} {out_params[j, k].tolist()} overlaps "
                    f"{OUTPUT_SET_NAMES[k + 1]} {out_params[j, k + 1].tolist()}"
                )
    return uni, in_params, out_params, gain


def input_coefficients(input_params: ArrayLike) -> Array:
    """Coefficients of the input memberships for :func:`mamdani_output`.

    Args:
        input_params: trapezoid breakpoints ``[a, b, c, d]`` in cm, shape ``(3, 5, 4)``
            (joint, set in rule order, breakpoint).

    Returns:
        ``(4, 3, 5)`` array ``[b, kl, c, kr]`` with ``kl = 1/(b - a)``,
        ``kr = 1/(d - c)`` (a huge slope for a vertical edge), such that
        ``mu(x) = clip(min(1 + (x - b) kl, 1 + (c - x) kr), 0, 1)``.
    """
    p = np.asarray(input_params, dtype=np.float64)
    a, b, c, d = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    with np.errstate(divide="ignore"):
        kl = np.where(b > a, 1.0 / (b - a), _VERTICAL_SLOPE)
        kr = np.where(d > c, 1.0 / (d - c), _VERTICAL_SLOPE)
    return np.ascontiguousarray(np.stack([b, kl, c, kr]))


def output_coefficients(output_params: ArrayLike) -> Array:
    """Coefficients of the output triangles for :func:`mamdani_output`.

    Args:
        output_params: triangle breakpoints ``[a, b, c]``, shape ``(3, 5, 3)``
            (joint, set in rule order, breakpoint), output units.

    Returns:
        ``(3, 3, 5)`` array ``[A0, A0 b, A0 (R - L)/3]`` with ``L = b - a``,
        ``R = c - b`` and the full triangle area ``A0 = (c - a)/2``.
    """
    p = np.asarray(output_params, dtype=np.float64)
    a, b, c = p[..., 0], p[..., 1], p[..., 2]
    area = 0.5 * (c - a)
    return np.ascontiguousarray(np.stack([area, area * b, area * ((c - b) - (b - a)) / 3.0]))


def validate_output_samples(output_samples: Any, where: str = "FuzzyController") -> int | None:
    """``None`` (the exact centroid) or the number of output samples, an integer >= 2.

    Raises:
        ConfigError: for anything else (a bool, a float, a number < 2).
    """
    if output_samples is None:
        return None
    if isinstance(output_samples, bool) or not isinstance(output_samples, (int, np.integer)) or output_samples < 2:
        raise ConfigError(
            f"{where}.output_samples must be None (the exact centroid) or an integer >= 2 "
            f"(MATLAB's NumSamplePoints, 101 by default there), got {output_samples!r}"
        )
    return int(output_samples)


def sample_coefficients(output_params: ArrayLike, lo: float, hi: float, n_samples: int) -> tuple[Array, Array]:
    """Output samples for :func:`mamdani_output_sampled` (the sampled centroid, MATLAB's).

    The samples are ``x_i = lo + i (hi - lo)/(n_samples - 1)`` (the last one may
    differ from ``hi`` by rounding, as in MATLAB's evaluator). Per joint only the
    samples where some output triangle is nonzero are kept (the others add 0 to
    both sums of the centroid); the joints are padded to the same count ``M``
    with ``x = 0`` and zero membership.

    Args:
        output_params: triangles ``[a, b, c]``, shape ``(3, 5, 3)``, output units.
        lo, hi: output universe. n_samples: number of samples ``N >= 2``.

    Returns:
        ``(x (3, M), mu (3, 5, M))``: the kept sample points and the membership of
        each in each output triangle (``trimf``: 0 at ``a`` and ``c``, 1 at ``b``).
    """
    p = np.asarray(output_params, dtype=np.float64)
    n = int(n_samples)
    x = lo + (hi - lo) / (n - 1) * np.arange(n, dtype=np.float64)
    a, b, c = (p[..., i, None] for i in range(3))  # (3, 5, 1)
    mu = np.zeros(p.shape[:2] + (n,))
    with np.errstate(divide="ignore", invalid="ignore"):
        up = (a < x) & (x < b)
        mu = np.where(up, (x - a) / (b - a), mu)
        down = (b < x) & (x < c)
        mu = np.where(down, (c - x) / (c - b), mu)
    mu = np.where(x == b, 1.0, mu)
    keep = [np.flatnonzero(mu[j].max(axis=0) > 0.0) for j in range(p.shape[0])]
    m = max(len(k) for k in keep)
    xs = np.zeros((p.shape[0], m))
    mus = np.zeros((p.shape[0], p.shape[1], m))
    for j, k in enumerate(keep):
        xs[j, : len(k)] = x[k]
        mus[j, :, : len(k)] = mu[j][:, k]
    return xs, mus


DEFAULT_UNIVERSE, DEFAULT_INPUT_PARAMS, DEFAULT_OUTPUT_PARAMS, _DEFAULT_GAIN = validate_fuzzy_params()
#: Default input-membership coefficients, ``(4, 3, 5)``.
DEFAULT_IN_COEF: Array = input_coefficients(DEFAULT_INPUT_PARAMS)
#: Default output-triangle coefficients, ``(3, 3, 5)``.
DEFAULT_OUT_COEF: Array = output_coefficients(DEFAULT_OUTPUT_PARAMS)


def _cut_levels(error_cm: ArrayLike, in_coef: Array, lo: float, hi: float) -> tuple[Array, Array]:
    """Cut level of each rule (the membership of the clipped error, cm, in its input set), ``(..., 3, 5)``.

    Returns ``(h, t)``: the cut levels and a scratch array of the same shape (reused by the caller).
    """
    e = np.asarray(error_cm, dtype=np.float64)
    if e.ndim == 0 or e.shape[-1] != 3:
        raise ValueError(f"error_cm must have shape (..., 3) (one error per joint, cm), got shape {e.shape}")
    x = np.clip(e, lo, hi)[..., None]  # (..., 3, 1)
    bl, kl, cr, kr = in_coef
    h = x - bl
    h *= kl
    h += 1.0
    t = np.subtract(cr, x)
    t *= kr
    t += 1.0
    np.minimum(h, t, out=h)
    np.clip(h, 0.0, 1.0, out=h)
    return h, t


def mamdani_output(
    error_cm: ArrayLike,
    in_coef: Array = DEFAULT_IN_COEF,
    out_coef: Array = DEFAULT_OUT_COEF,
    lo: float = DEFAULT_UNIVERSE_CM[0],
    hi: float = DEFAULT_UNIVERSE_CM[1],
) -> Array:
    """Exact Mamdani output (output units) of the three joint controllers, paper section 5.

    Pure array function: no state, no Python loop over elements.

    Args:
        error_cm: joint position errors ``d_ref - d`` in cm, shape ``(..., 3)``.
        in_coef: input coefficients from :func:`input_coefficients`, ``(4, 3, 5)``.
        out_coef: output coefficients from :func:`output_coefficients`, ``(3, 3, 5)``.
        lo, hi: universe; the error is clipped to ``[lo, hi]`` first.

    Returns:
        Defuzzified output, output units (multiply by the gain for newtons), shape
        ``(..., 3)``; 0 where no rule fires; NaN where the error is NaN.
    """
    h, t = _cut_levels(error_cm, in_coef, lo, hi)
    area, m_b, m_s = out_coef
    # Centroid = sum_k moment_k / sum_k area_k with (module docstring)
    # area_k = A0 g, moment_k = A0 b g + A0 (R - L)/3 q, g = h (2 - h), q = h (3 - 3h + h^2).
    np.subtract(h, 3.0, out=t)
    t *= h
    t += 3.0
    t *= h  # q
    num = np.einsum("...jk,jk->...j", t, m_s)
    np.subtract(2.0, h, out=t)
    t *= h  # g
    num += np.einsum("...jk,jk->...j", t, m_b)
    den = np.einsum("...jk,jk->...j", t, area)
    den += den == 0.0  # no rule fires: num == 0, output 0 (NaN stays NaN)
    num /= den
    return num


def mamdani_output_sampled(
    error_cm: ArrayLike,
    in_coef: Array,
    sample_x: Array,
    sample_mu: Array,
    lo: float = DEFAULT_UNIVERSE_CM[0],
    hi: float = DEFAULT_UNIVERSE_CM[1],
) -> Array:
    """Mamdani output (output units) with the sampled centroid (MATLAB's; module docstring).

    Args:
        error_cm: joint position errors ``d_ref - d`` in cm, shape ``(..., 3)``.
        in_coef: input coefficients from :func:`input_coefficients`, ``(4, 3, 5)``.
        sample_x, sample_mu: the output samples from :func:`sample_coefficients`,
            ``(3, M)`` and ``(3, 5, M)``.
        lo, hi: universe; the error is clipped to ``[lo, hi]`` first.

    Returns:
        ``sum_i x_i mu_i / sum_i mu_i`` with ``mu_i = max_k min(h_k, mu_k(x_i))``,
        shape ``(..., 3)``; 0 where no sample has membership; NaN where the error is NaN.
    """
    h, _ = _cut_levels(error_cm, in_coef, lo, hi)
    mu = np.minimum(h[..., 0, None], sample_mu[:, 0])  # (..., 3, M)
    for k in range(1, sample_mu.shape[1]):
        np.maximum(mu, np.minimum(h[..., k, None], sample_mu[:, k]), out=mu)
    num = np.einsum("...jm,jm->...j", mu, sample_x)
    den = mu.sum(axis=-1)
    den += den == 0.0  # nothing sampled fires: num == 0, output 0 (NaN stays NaN)
    num /= den
    return num


class FuzzyController(Controller):
    """The paper's per-joint Mamdani fuzzy controller (section 5), exact and batched.

    ``Q = output_gain * u(m_to_cm(d_ref - d))`` N, with ``u`` the Mamdani output
    (:func:`mamdani_output`) in output units. Velocities and accelerations are
    ignored (the paper's controller sees the position error only).

    Args:
        input_sets: overrides of the input sets, set name -> breakpoints in cm
            (a list shared by the joints or three lists); see
            :data:`DEFAULT_INPUT_SETS`.
        output_sets: overrides of the output triangles, output units; see
            :data:`DEFAULT_OUTPUT_SETS`. They must be ordered and disjoint.
        universe: ``[lo, hi]`` universe of discourse, cm (input) and output units.
        output_gain: newtons per output unit (default 1.0 N).
        output_samples: ``None`` (default): the exact centroid. An integer ``N >= 2``:
            the centroid over ``N`` samples of the output universe, as MATLAB's
            Mamdani inference computes it (``N = 101`` there by default; module
            docstring, *Sampled centroid*).

    Raises:
        ConfigError: for an invalid parameter.
    """

    name = "fuzzy"
    _keys: tuple[str, ...] = ("input_sets", "output_sets", "universe", "output_gain", "output_samples")

    def __init__(
        self,
        input_sets: Mapping[str, ArrayLike] | None = None,
        output_sets: Mapping[str, ArrayLike] | None = None,
        universe: ArrayLike = DEFAULT_UNIVERSE_CM,
        output_gain: float = DEFAULT_OUTPUT_GAIN,
        output_samples: int | None = None,
    ) -> None:
        uni, ip, op, gain = validate_fuzzy_params(
            input_sets, output_sets, universe, output_gain, where=type(self).__name__
        )
        #: ``None`` (exact centroid) or the number of output samples of the centroid.
        self.output_samples: int | None = validate_output_samples(output_samples, type(self).__name__)
        #: Universe ``[lo, hi]``, cm.
        self.universe: Array = uni
        #: Input trapezoids ``[a, b, c, d]`` (triangles as ``[a, b, b, c]``), cm, ``(3, 5, 4)``.
        self.input_params: Array = ip
        #: Output triangles ``[a, b, c]``, output units, ``(3, 5, 3)``.
        self.output_params: Array = op
        #: Newtons per output unit.
        self.output_gain: float = gain
        self.in_coef: Array = input_coefficients(ip)
        self.out_coef: Array = output_coefficients(op)
        self._lo, self._hi = float(uni[0]), float(uni[1])
        self.sample_x: Array | None = None
        self.sample_mu: Array | None = None
        if self.output_samples is not None:
            #: The kept output samples ``(3, M)`` and memberships ``(3, 5, M)`` (:func:`sample_coefficients`).
            self.sample_x, self.sample_mu = sample_coefficients(op, self._lo, self._hi, self.output_samples)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], model_params: object = None) -> FuzzyController:
        """Build from a mapping with the constructor's keys (unknown keys: :class:`ConfigError`).

        ``model_params`` is ignored (the fuzzy law uses no model of the robot); it is there so that every
        registered controller builds the same way (:func:`pdr_gym.controllers.make_controller`).
        """
        check_keys(data.keys(), cls._keys, cls.__name__)
        return cls(**dict(data))

    @classmethod
    def from_yaml(cls, path: str | os.PathLike[str]) -> FuzzyController:
        """Build from a YAML file such as ``configs/controllers/fuzzy.yaml``."""
        return cls.from_dict(load_yaml(path))

    def evaluate(self, error_cm: ArrayLike) -> Array:
        """Mamdani output in output units for errors in cm, shape ``(..., 3)``."""
        if self.sample_x is not None and self.sample_mu is not None:  # set together (sampled centroid)
            return mamdani_output_sampled(error_cm, self.in_coef, self.sample_x, self.sample_mu, self._lo, self._hi)
        return mamdani_output(error_cm, self.in_coef, self.out_coef, self._lo, self._hi)

    def compute(self, d: Array, d_dot: Array, d_ref: Array, d_ref_dot: Array, d_ref_ddot: Array) -> Array:
        """Carriage force command, N, shape ``(..., 3)``; positions in m (SI)."""
        u = self.evaluate(m_to_cm(np.subtract(d_ref, d)))
        if self.output_gain != 1.0:
            u *= self.output_gain
        return u

    def kernel_form(self) -> KernelForm | None:
        """The kernel's fuzzy law (``CTRL_FUZZY``): gains ``output_gain, u_min, u_max, sampled, n_samples``, the rule table
        and, for the sampled centroid, the samples."""
        if type(self) is not FuzzyController:  # a subclass may change compute()
            return None
        from pdr_gym import servo

        sx = self.sample_x
        gains = servo.FUZZY_GAINS.pack(output_gain=self.output_gain, u_min=self.universe[0], u_max=self.universe[1],
                                       sampled=0.0 if sx is None else 1.0,
                                       n_samples=0.0 if sx is None else float(sx.shape[1]))
        tables: tuple[Array, ...] = (servo.fuzzy_table(self.input_params, self.output_params),)
        if sx is not None:
            tables += (servo.fuzzy_sample_table(sx, self.sample_mu),)  # type: ignore[arg-type]
        return KernelForm(servo.CTRL_FUZZY, gains, tables)

    def __repr__(self) -> str:
        samples = "" if self.output_samples is None else f", output_samples={self.output_samples}"
        return f"FuzzyController(output_gain={self.output_gain}, universe={self.universe.tolist()}{samples})"
