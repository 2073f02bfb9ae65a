"""Reference implementation of the paper's fuzzy baseline with ``skfuzzy.control`` (slow).

The same controller as :mod:`pdr_gym.controllers.fuzzy` (paper section 5; read
that module's docstring for the sets, the errata, the clipping of the input to
the universe, the meaning of the output as ``output_gain`` N per unit and the
no-rule-fires convention), built literally with scikit-fuzzy's Mamdani machinery:
one ``Antecedent`` (error, cm), one ``Consequent`` (output, centroid), five
``Rule`` objects, a ``ControlSystem`` and a ``ControlSystemSimulation`` per joint
(joint 3 differs in IZ). It costs milliseconds per evaluation and exists to
check the fast evaluator and for users who want the scikit-fuzzy objects.

Universe sampling
-----------------
scikit-fuzzy represents each membership function by its values on the
universe grid and interpolates linearly between grid points, so the sets are
represented exactly iff every breakpoint is a grid point. The universe is
``np.linspace(lo, hi, n)`` with ``n = (hi - lo)/step + 1`` (step 0.01 cm by
default), and every breakpoint is then put on it exactly: the grid point within
``1e-6 step`` of a breakpoint is replaced by the breakpoint (``linspace`` gives
``-0.19999999999999574`` for ``-0.2``), and a breakpoint off the grid is
inserted. At defuzzification scikit-fuzzy inserts the cut-level crossing points
(``CrispValueCalculator.find_memberships`` via ``_interp_universe_fast``) and
integrates each piecewise-linear segment exactly (``skfuzzy.defuzzify.centroid``),
so the result is exact up to rounding and independent of ``step``.

Inputs beyond the universe are clipped by ``ControlSystemSimulation``
(``clip_to_bounds=True``). Where no rule fires scikit-fuzzy drops the output
(scalar mode) or raises (array mode); this module returns 0 there.

Sampled centroid (``output_samples=N``, MATLAB's)
-------------------------------------------------
``skfuzzy.control`` always integrates the aggregate exactly, so the sampled
centroid is built from scikit-fuzzy's functional Mamdani API instead, on the
same discretisation as MATLAB: the cut levels are ``interp_membership`` of the
(clipped) error in the input sets on the grid above, the output sets are
``trimf`` on the ``N`` sample points ``x_i = lo + i (hi - lo)/(N - 1)``, the
aggregate is ``fmax`` over ``fmin(cut_k, trimf_k)``, and the output is
``skfuzzy.defuzz(x, mu, "centroid")`` over the samples padded with one
zero-membership point at each end. scikit-fuzzy's centroid integrates the
piecewise-linear interpolant of the samples; with zero membership at both ends
its moment and area are exactly ``step sum_i x_i mu_i`` and ``step sum_i mu_i``
(trapezoid rule, whose end correction vanishes), i.e. MATLAB's discrete
``sum_i x_i mu_i / sum_i mu_i``. Unpadded they differ wherever NLO or PLO fire
(their membership at the universe ends is nonzero).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pdr_gym.controllers.base import Controller
from pdr_gym.controllers.fuzzy import (
    DEFAULT_OUTPUT_GAIN,
    DEFAULT_UNIVERSE_CM,
    INPUT_SET_NAMES,
    OUTPUT_SET_NAMES,
    validate_output_samples,
    validate_fuzzy_params,
)
from pdr_gym.errors import ConfigError
from pdr_gym.units import m_to_cm

__all__ = ["SkfuzzyFuzzyController", "skfuzzy_output", "skfuzzy_outputs", "build_universe", "sample_universe"]

Array = NDArray[np.float64]

# scikit-fuzzy 0.5 calls np.maximum(a, b, out) positionally, deprecated in numpy 2.
_NP_MAXIMUM_WARNING = "Passing more than 2 positional arguments to np.maximum"


def build_universe(lo: float, hi: float, step: float, breakpoints: ArrayLike) -> Array:
    """Grid ``[lo, hi]`` at ``step`` with every breakpoint exactly on it (see module docstring)."""
    if not (np.isfinite(step) and step > 0.0):
        raise ConfigError(f"step must be a finite number > 0 (cm), got {step!r}")
    n_steps = (hi - lo) / step
    n = int(round(n_steps))
    if n < 1 or abs(n - n_steps) > 1e-9 * max(1.0, n_steps):
        raise ConfigError(f"step must divide the universe [{lo}, {hi}] into whole steps, got {step!r}")
    grid = np.linspace(lo, hi, n + 1)
    extra = []
    for bp in np.unique(np.asarray(breakpoints, dtype=np.float64)):
        i = int(np.clip(np.searchsorted(grid, bp), 1, n))
        near = i if abs(grid[i] - bp) <= abs(grid[i - 1] - bp) else i - 1
        if abs(grid[near] - bp) <= 1e-6 * step:
            grid[near] = bp
        else:
            extra.append(bp)
    return np.union1d(grid, extra)


def sample_universe(lo: float, hi: float, n_samples: int) -> Array:
    """MATLAB's ``n_samples`` output sample points ``lo + i (hi - lo)/(n_samples - 1)``."""
    return lo + (hi - lo) / (n_samples - 1) * np.arange(n_samples, dtype=np.float64)


class SkfuzzyFuzzyController(Controller):
    """The paper's fuzzy controller (section 5) evaluated with ``skfuzzy.control`` (slow reference).

    Same parameters and units as :class:`pdr_gym.controllers.fuzzy.FuzzyController`:
    errors in cm inside, forces ``output_gain * u`` N out.

    Args:
        input_sets, output_sets, universe, output_gain: as for ``FuzzyController``.
        step: universe grid step, cm (default 0.01; any step gives the same result
            up to rounding, as breakpoints are always put on the grid).
        output_samples: ``None`` (exact centroid, ``skfuzzy.control``) or the number
            of output samples of MATLAB's sampled centroid (module docstring).

    Attributes:
        systems: the three ``skfuzzy.control.ControlSystem`` objects (joints 1, 2, 3).
        simulations: one ``ControlSystemSimulation`` per joint.
    """

    name = "fuzzy_skfuzzy"

    def __init__(
        self,
        input_sets: Mapping[str, ArrayLike] | None = None,
        output_sets: Mapping[str, ArrayLike] | None = None,
        universe: ArrayLike = DEFAULT_UNIVERSE_CM,
        output_gain: float = DEFAULT_OUTPUT_GAIN,
        step: float = 0.01,
        output_samples: int | None = None,
    ) -> None:
        from skfuzzy import control as ctrl
        from skfuzzy import membership as mf

        uni, ip, op, gain = validate_fuzzy_params(
            input_sets, output_sets, universe, output_gain, where=type(self).__name__
        )
        self.universe, self.input_params, self.output_params = uni, ip, op
        self.output_gain = gain
        self.step = float(step)
        self.output_samples = validate_output_samples(output_samples, type(self).__name__)
        #: The sample points of the sampled centroid (None for the exact centroid).
        self.samples: Array | None = None
        if self.output_samples is not None:
            self.samples = sample_universe(float(uni[0]), float(uni[1]), self.output_samples)
        self.input_mfs: list[Array] = []  # per joint (5, grid): the input sets on the grid
        self.sample_mfs: list[Array] = []  # per joint (5, samples): the output sets at the samples
        self.systems: list[Any] = []
        self.simulations: list[Any] = []
        self.grids: list[Array] = []
        for j in range(3):
            grid = build_universe(float(uni[0]), float(uni[1]), self.step, np.concatenate([ip[j].ravel(), op[j].ravel()]))
            error = ctrl.Antecedent(grid, "error")
            output = ctrl.Consequent(grid, "output", defuzzify_method="centroid")
            for k, name in enumerate(INPUT_SET_NAMES):
                a, b, c, d = ip[j, k]
                error[name] = mf.trimf(grid, [a, b, d]) if b == c else mf.trapmf(grid, [a, b, c, d])
            for k, name in enumerate(OUTPUT_SET_NAMES):
                output[name] = mf.trimf(grid, op[j, k])
            rules = [ctrl.Rule(error[i], output[o]) for i, o in zip(INPUT_SET_NAMES, OUTPUT_SET_NAMES)]
            system = ctrl.ControlSystem(rules)
            self.systems.append(system)
            self.simulations.append(ctrl.ControlSystemSimulation(system, clip_to_bounds=True, cache=False))
            self.grids.append(grid)
            self.input_mfs.append(np.array([error[name].mf for name in INPUT_SET_NAMES]))
            if self.samples is not None:
                self.sample_mfs.append(np.array([mf.trimf(self.samples, op[j, k]) for k in range(5)]))

    @staticmethod
    def _check_joint(joint: int) -> int:
        if isinstance(joint, bool) or not isinstance(joint, (int, np.integer)) or not 0 <= joint <= 2:
            raise ConfigError(
                f"joint must be a 0-based joint index 0, 1 or 2 (the paper's joints 1, 2, 3), got {joint!r}"
            )
        return int(joint)

    def _sampled_output(self, error_cm: float, j: int) -> float:
        """MATLAB's sampled centroid with scikit-fuzzy's functional API (module docstring)."""
        import skfuzzy as fuzz

        assert self.samples is not None
        x = min(max(float(error_cm), float(self.universe[0])), float(self.universe[1]))
        grid = self.grids[j]
        agg = np.zeros_like(self.samples)
        for k in range(5):
            cut = fuzz.interp_membership(grid, self.input_mfs[j][k], x)
            agg = np.fmax(agg, np.fmin(cut, self.sample_mfs[j][k]))
        if not np.any(agg > 0.0):
            return 0.0
        u = self.samples
        step = u[1] - u[0]
        padded_x = np.concatenate([[u[0] - step], u, [u[-1] + step]])
        padded_mu = np.concatenate([[0.0], agg, [0.0]])
        return float(fuzz.defuzz(padded_x, padded_mu, "centroid"))

    def output(self, error_cm: float, joint: int) -> float:
        """scikit-fuzzy output (output units) for one scalar error in cm; 0 if no rule fires."""
        if self.samples is not None:
            return self._sampled_output(error_cm, self._check_joint(joint))
        sim = self.simulations[self._check_joint(joint)]
        sim.input["error"] = float(error_cm)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=_NP_MAXIMUM_WARNING, category=DeprecationWarning)
            sim.compute()
        return float(sim.output.get("output", 0.0))

    def outputs(self, error_cm: ArrayLike, joint: int) -> Array:
        """scikit-fuzzy output (output units) for an array of errors in cm, array-input mode.

        Elements where no rule fires (scikit-fuzzy raises there) are 0.
        """
        from skfuzzy.defuzzify import EmptyMembershipError

        j = self._check_joint(joint)
        e = np.array(error_cm, dtype=np.float64)
        if e.size == 0:
            return np.zeros(e.shape)
        if self.samples is not None:
            return np.array([self._sampled_output(v, j) for v in e.ravel()]).reshape(e.shape)
        sim = self.simulations[j]
        sim.reset()
        sim._array_shape = None
        sim.input["error"] = e
        empty = False
        try:
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message=_NP_MAXIMUM_WARNING, category=DeprecationWarning)
                sim.compute()
            out = sim.output.get("output")
            if out is None:
                empty = True
            else:
                out = np.asarray(out, dtype=np.float64).reshape(e.shape)
        except EmptyMembershipError:
            empty = True  # some element fires no rule: scikit-fuzzy gives up on the whole array
        finally:
            # Return the simulation to scalar mode (skfuzzy does not clear _array_inputs itself).
            sim.reset()
            sim._array_inputs = False
            sim._array_shape = None
        if empty:
            out = np.array([self.output(v, j) for v in e.ravel()]).reshape(e.shape)
        return out

    def evaluate(self, error_cm: ArrayLike) -> Array:
        """Output units for errors in cm of shape ``(..., 3)`` (one scalar compute per element)."""
        e = np.asarray(error_cm, dtype=np.float64)
        if e.ndim == 0 or e.shape[-1] != 3:
            raise ValueError(f"error_cm must have shape (..., 3), got shape {e.shape}")
        flat = e.reshape(-1, 3)
        out = np.array([[self.output(row[j], j) for j in range(3)] for row in flat]).reshape(e.shape)
        return out

    def compute(self, d: Array, d_dot: Array, d_ref: Array, d_ref_dot: Array, d_ref_ddot: Array) -> Array:
        """Carriage force command, N, shape ``(..., 3)``; positions in m (SI)."""
        return self.output_gain * self.evaluate(m_to_cm(np.subtract(d_ref, d)))

    def __repr__(self) -> str:
        samples = "" if self.output_samples is None else f", output_samples={self.output_samples}"
        return f"SkfuzzyFuzzyController(output_gain={self.output_gain}, step={self.step}{samples})"


_DEFAULT: SkfuzzyFuzzyController | None = None


def _default() -> SkfuzzyFuzzyController:
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = SkfuzzyFuzzyController()
    return _DEFAULT


def skfuzzy_output(error_cm: float, joint: int) -> float:
    """scikit-fuzzy output (output units) of the paper's controller for one error (cm).

    ``joint`` is the 0-based joint index (0, 1, 2 = the paper's joints 1, 2, 3).
    """
    return _default().output(error_cm, joint)


def skfuzzy_outputs(error_cm: ArrayLike, joint: int) -> Array:
    """Array-input version of :func:`skfuzzy_output` (scikit-fuzzy's array mode)."""
    return _default().outputs(error_cm, joint)
