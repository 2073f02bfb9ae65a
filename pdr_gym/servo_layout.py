"""The servo loop's packed arrays: their layout tables, column constants and packing (no compiled code).

Part of :mod:`pdr_gym.servo` (which re-exports every name defined here). The batch lives in four
arrays so that a kernel call converts few arguments: ``X`` (per-robot float64 state,
:func:`x_layout`), ``Z`` (per-robot int64 counters, :data:`Z_LAYOUT`), ``R`` (per-robot constants:
plant and controller-model parameters, via points and knot times, :func:`r_layout`) and ``C``
(constants shared by the batch: controller, task, integrator, :data:`C_LAYOUT`,
:func:`pack_constants`); a block of robots works in the scratch rows :data:`W_LAYOUT`. Each layout
is one table of ``(name, shape)`` (:class:`Layout`); the compile-time column constants (``X_*``,
``Z_*``, ``C_*``, ``W_*``) that the kernels (:mod:`pdr_gym.servo_plant`,
:mod:`pdr_gym.servo_kernels`, :mod:`pdr_gym.servo`) read are looked up in it by name, and
:class:`pdr_gym.envs.core.TrackingCore` reads and writes the batch only through the named views it
makes of the same tables (typed by :class:`LayoutFields`).
"""

from __future__ import annotations

import math
from typing import overload

import numpy as np
from numpy.typing import NDArray

from pdr_gym.params import RobotParams
from pdr_gym.units import CM

_M_TO_CM = 1.0 / CM  # the fuzzy controller's universe is in cm (pdr_gym.units)

# --------------------------------------------------------------------- the layout tables
class Layout:
    """Named fields packed side by side along the last axis of an array, from one table of ``(name, shape)``.

    Every offset of the packed arrays comes from such a table: a field of shape ``s`` takes
    ``prod(s)`` consecutive columns after the previous field, ``()`` is one column. The module's
    compile-time constants (``X_D``, ``Z_TERM``, ``C_GAINS``, ``W_QC`` ...) are looked up here by
    name, and :meth:`views` gives the core every field of a batch array as a named view.

    >>> L = Layout((("d", (3,)), ("t", ())))
    >>> L.start("d", "t"), L.width
    ((0, 3), 4)
    """

    def __init__(self, fields: tuple[tuple[str, tuple[int, ...]], ...]) -> None:
        self.fields: tuple[tuple[str, tuple[int, ...]], ...] = tuple((str(n), tuple(int(k) for k in s)) for n, s in fields)
        self.offset: dict[str, int] = {}
        self.shape: dict[str, tuple[int, ...]] = {}
        o = 0
        for name, shape in self.fields:
            if name in self.offset:
                raise ValueError(f"Layout: field {name!r} appears twice")
            self.offset[name] = o
            self.shape[name] = shape
            o += math.prod(shape)
        #: Columns of the whole row.
        self.width = o

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.fields)

    @overload
    def start(self, name: str, /) -> int: ...
    @overload
    def start(self, name: str, second: str, /, *names: str) -> tuple[int, ...]: ...

    def start(self, *names: str) -> int | tuple[int, ...]:
        """The first column of each named field (one int for one name)."""
        out = tuple(self.offset[n] for n in names)
        return out[0] if len(out) == 1 else out

    def size(self, name: str) -> int:
        """Number of columns of a field."""
        return math.prod(self.shape[name])

    def cols(self, name: str) -> slice:
        """The columns of a field."""
        o = self.offset[name]
        return slice(o, o + self.size(name))

    def span(self, first: str, last: str) -> slice:
        """The columns from field ``first`` through field ``last`` (contiguous by construction)."""
        lo, hi = self.offset[first], self.offset[last] + self.size(last)
        if hi < lo:
            raise ValueError(f"Layout.span: {last!r} comes before {first!r}")
        return slice(lo, hi)

    def pack(self, **values: object) -> NDArray[np.float64]:
        """A float64 row (width,) with every field set from ``values`` (by name; all fields, nothing else)."""
        if set(values) != set(self.offset):
            raise ValueError(f"Layout.pack: expected the fields {self.names}, got {tuple(values)}")
        row = np.empty(self.width)
        for name, value in values.items():
            row[self.cols(name)] = np.asarray(value, dtype=np.float64).reshape(-1)
        return row

    def views(self, A: NDArray) -> dict[str, NDArray]:
        """Every field of a batch array ``A`` (N, width) as a view of shape ``(N, *shape)`` (``(N,)`` for ``()``)."""
        if A.ndim != 2 or A.shape[1] != self.width:
            raise ValueError(f"Layout.views: expected an array (N, {self.width}), got shape {A.shape}")
        n = A.shape[0]
        out = {}
        for name, shape in self.fields:
            o = self.offset[name]
            v = A[:, o] if shape == () else A[:, o:o + math.prod(shape)].reshape((n, *shape))
            if not np.may_share_memory(v, A):  # never a copy: the kernel must see what the view writes
                raise ValueError(f"Layout.views: field {name!r} of an array of strides {A.strides} is not a view")
            out[name] = v
        return out


#: The packed row of :class:`RobotParams` (:func:`pack_params`): attribute names of ``RobotParams``.
PARAMS = Layout((("rho", ()), ("L", ()), ("l", ()), ("carriage_mass", ()), ("platform_mass", ()), ("g", ()),
                 ("viscous_friction", ()), ("coulomb_friction", ()), ("coulomb_velocity_eps", ()),
                 ("force_limit", ()), ("d_min", ()), ("d_max", ())))
N_PARAMS = PARAMS.width
_RHO, _L, _LOFF, _MC, _MP, _G, _B, _FC, _VEPS, _FMAX, _DMIN, _DMAX = PARAMS.start(*PARAMS.names)
#: Column of the force limit, travel limits in a packed parameter row.
IDX_FMAX, IDX_DMIN, IDX_DMAX = _FMAX, _DMIN, _DMAX

CTRL_NONE, CTRL_FUZZY, CTRL_PD, CTRL_CT = 0, 1, 2, 3  # the kernel's laws (a controller's kernel_form names one)
STATUS_OK, STATUS_JOINT_LIMIT, STATUS_SINGULAR, STATUS_DIVERGED = 0, 1, 2, 3
STATUS_NAMES = {
    STATUS_OK: "",
    STATUS_JOINT_LIMIT: "joint_limit",
    STATUS_SINGULAR: "near_singular",
    STATUS_DIVERGED: "diverged",
}
METHOD_RK4, METHOD_EULER, METHOD_CONST_ACCEL = 0, 1, 2
#: Integrators of the plant by name (the env's ``integrator=`` option; :data:`pdr_gym.dynamics.INTEGRATORS`).
METHODS = {"rk4": METHOD_RK4, "euler": METHOD_EULER, "const_accel": METHOD_CONST_ACCEL}


#: Width of one slot of the measurement delay ring (positions, velocities) and of the command ring (forces).
MEAS_W, CMD_W = 6, 3


def x_layout(meas_ring: int, cmd_ring: int) -> Layout:
    """Columns of the float64 batch state ``X``: state, results, perturbations, then the two delay rings.

    The info entries (``err_now`` .. ``sq_force``) are contiguous, so that an env copies them in one slice.
    """
    return Layout((
        ("d", (3,)), ("v", (3,)), ("t", ()),  # carriage positions (m), velocities (m/s), time (s)
        # at the step's end: tracking error (m), baseline force (N), applied force (N), residual (N);
        # over the step: sums of e^2 (m^2), max |e| (m), sums of Q^2 (N^2)
        ("err_now", (3,)), ("base_force", (3,)), ("applied", (3,)), ("residual", (3,)),
        ("sq_err", (3,)), ("max_err", (3,)), ("sq_force", (3,)),
        ("push", (3,)), ("action", (3,)), ("reward", ()), ("duration", ()),  # platform push (N), action taken, reward, trajectory duration (s)
        ("prev_action", (3,)),  # the action of the step before (for the action-rate cost; 0 after a reset)
        # written in Python around the kernel: the observed error's integral (m s) and the actions' slow mean
        ("err_int", (3,)), ("act_mean", (3,)),
        # each joint's scale s of the baseline's feedback bandwidth (kp s^2, kd s): 1 from the start and after a
        # reset, set from the action in action_mode "bandwidth" only
        ("gain", (3,)),
        # servo-loop perturbations: noise std of the measured position (m), velocity (m/s) and of the actuator
        # force (N); first-order actuator lag (s); measurement low-pass coefficient (0 = off); the lag's and the
        # filter's states
        ("sigma_pos", ()), ("sigma_vel", ()), ("sigma_act", ()), ("lag", ()), ("filter_alpha", ()),
        ("q_act", (3,)), ("filter_state", (MEAS_W,)),
        ("hist_meas", (meas_ring, MEAS_W)), ("hist_cmd", (cmd_ring, CMD_W)),  # delay rings
    ))


(X_D, X_V, X_T, X_ERR, X_BASE, X_APPL, X_RES, X_SQE, X_MAXE, X_SQF, X_PUSH, X_ACT, X_REW, X_DUR, X_PREV,
 X_GAIN, X_SIGP, X_SIGV, X_SIGA, X_LAG, X_FALPHA, X_QACT, X_FILT) = x_layout(0, 0).start(
    "d", "v", "t", "err_now", "base_force", "applied", "residual", "sq_err", "max_err", "sq_force", "push", "action",
    "reward", "duration", "prev_action", "gain", "sigma_pos", "sigma_vel", "sigma_act", "lag", "filter_alpha", "q_act",
    "filter_state")
#: Width of the info block: the columns ``err_now`` .. ``sq_force`` of X (contiguous, from X_ERR), which the kernel also
#: writes into a step's info array when it is given one (``servo_steps``' ``info``).
INFO_W = X_PUSH - X_ERR
NX = x_layout(0, 0).start("hist_meas")  # the ring buffers of measurement (H_m x 6) and command (H_c x 3) delays follow

#: Columns of the int64 batch counters ``Z``.
Z_LAYOUT = Layout((("status", ()), ("steps", ()), ("max_steps", ()), ("nseg", ()), ("term", ()), ("trunc", ()),
                   ("meas_delay", ()), ("cmd_delay", ()), ("ring_head", ()), ("segment", ()),
                   ("order", ())))  # order: scratch, the stepping robots' indices in order
NZ = Z_LAYOUT.width
(Z_STATUS, Z_STEPS, Z_MAXSTEPS, Z_NSEG, Z_TERM, Z_TRUNC, Z_MDELAY, Z_ADELAY, Z_HEAD, Z_SEG,
 Z_IDX) = Z_LAYOUT.start(*Z_LAYOUT.names)


def r_layout(k_max: int) -> Layout:
    """Columns of a per-robot constant row ``R``: plant and controller-model parameters, via points, knot times."""
    return Layout((("plant", (N_PARAMS,)), ("model", (N_PARAMS,)), ("via", (k_max, 3)), ("knots", (k_max,))))


# the kernel finds k_max from R's width (R_WIDTH_0 + R_WIDTH_PER_POINT k_max): the offsets are linear in k_max
R_VIA = r_layout(0).start("via")
_R_KNOTS_0 = r_layout(0).start("knots")
_R_KNOTS_PER_POINT = r_layout(1).start("knots") - _R_KNOTS_0
_R_WIDTH_0 = r_layout(0).width
_R_WIDTH_PER_POINT = r_layout(1).width - _R_WIDTH_0
assert all(r_layout(k).start("via", "knots") == (R_VIA, _R_KNOTS_0 + _R_KNOTS_PER_POINT * k)
           and r_layout(k).width == _R_WIDTH_0 + _R_WIDTH_PER_POINT * k for k in (2, 11, 100))

#: The fuzzy law's rule table per joint and set (:func:`fuzzy_table`), and its sampled centroid's per sample.
_FZW, _FZSW = 9, 6
#: Gains of the fuzzy law, and of PD and computed torque (:meth:`Controller.kernel_form`), at ``C[C_GAINS:]``.
FUZZY_GAINS = Layout((("output_gain", ()), ("u_min", ()), ("u_max", ()), ("sampled", ()), ("n_samples", ())))
#: PD and computed torque: gains (1/s^2 and 1/s for computed torque, N/m and N s/m for PD), the model's
#: gravity (PD) or friction (computed torque) compensation flag, and ``reference_delay`` (s): the feedback
#: compares the measurement with the reference that long ago (0: the reference now).
PD_GAINS = Layout((("kp", (3,)), ("kd", (3,)), ("compensation", ()), ("reference_delay", ())))
N_GAINS = max(FUZZY_GAINS.width, PD_GAINS.width)
#: The task's constants (:func:`pack_task`), in this order.
TASK = Layout((("error_scale", ()), ("action_cost", ()), ("max_step_cost", ()), ("termination_penalty", ()),
               ("obs_clip", ()), ("pos_scale", ()), ("vel_scale", ()), ("acc_scale", ()), ("force_scale", ()),
               ("method", ()), ("n_int", ()), ("action_rate_cost", ()), ("cost_shape", ()),
               ("prev_obs", ())))
#: Shapes of the per-step tracking cost, of ``m = mean(e^2) / error_scale^2`` (:func:`pack_task`).
COST_SHAPES = {"quadratic": 0, "log": 1, "huber": 2}
#: The shared constants ``C`` of a batch (:func:`pack_constants`); the sampled centroid's table (3 joints x M
#: samples x [x, mu_1 .. mu_5]) follows the fixed part: C has NC + 18 M entries then.
C_LAYOUT = Layout((("ctrl", ()), ("dt", ()), ("n_sub", ()), ("min_elevation", ()), ("residual_scale", ()),
                   ("own_residual", ()), ("meas_ring", ()), ("cmd_ring", ()), ("perturbed", ()),
                   ("log_bandwidth_ratio", ()),  # action_mode "bandwidth": ln of bandwidth_ratio; 0: "force"
                   ("bandwidth_beta", ()),  # its low-pass coefficient per agent step (1: the action's bandwidth at once)
                   *TASK.fields, ("gains", (N_GAINS,)), ("fuzzy", (3, 5, _FZW)),
                   ("fuzzy_ramps_bound", ())))  # 1.0: the fuzzy table's sets need no range test (fuzzy_ramps_bound)
NC = C_LAYOUT.width
(C_CTRL, C_DT, C_NSUB, C_MINEL, C_RSCALE, C_OWNRES, C_HM, C_HC, C_PERTURB, C_LOGBW, C_BWBETA,
 C_ERR, C_ACTC, C_MAXC, C_PEN, C_CLIP, C_POS, C_VEL, C_ACC, C_FORCE, C_METHOD, C_NINT, C_RATEC, C_SHAPE,
 C_PREVOBS, C_GAINS, C_FZ, C_FZRB) = C_LAYOUT.start(*C_LAYOUT.names)
C_TASK = C_LAYOUT.span(TASK.names[0], TASK.names[-1])
C_FZGAIN, C_FZLO, C_FZHI, C_FZSAMPLED, C_FZM = (C_GAINS + o for o in FUZZY_GAINS.start(*FUZZY_GAINS.names))
C_KP, C_KD, C_COMP, C_RDELAY = (C_GAINS + o for o in PD_GAINS.start(*PD_GAINS.names))
C_FZS = NC
#: Robots per block (lanes of the vectorised loops). 32: a block's scratch array ``W`` (NW rows) is about one L1 data
#: cache of the project's machine (32 KiB when this was measured; 34 KiB since the pose check keeps its leg vectors).
#: Against 64 lanes (``benchmarks/bench_ab.py``, alternating rounds, N = 256-4096): 1.02-1.23x on one thread,
#: 0.96-1.11x on two; 16 lanes 0.85-0.92x. Results do not depend on it (lanes are independent).
BLOCK = 32
#: Batches up to this size run in the serial build.
SERIAL_MAX = 64


def pack_params(params: RobotParams) -> NDArray[np.float64]:
    """Pack :class:`RobotParams` into a float64 row of length :data:`N_PARAMS` (:data:`PARAMS`)."""
    return PARAMS.pack(**{name: getattr(params, name) for name in PARAMS.names})


def pack_controller(controller: object | None) -> tuple[int, NDArray[np.float64], tuple[NDArray[np.float64], ...], NDArray[np.float64] | None]:
    """``(ctrl_id, gains, tables, model_params_row)`` of a controller the kernel runs, from its ``kernel_form()``.

    ``None`` is the zero baseline (``CTRL_NONE``). A controller describes its compiled form itself
    (:meth:`pdr_gym.controllers.Controller.kernel_form`, a :class:`~pdr_gym.controllers.KernelForm`);
    raises ``TypeError`` for one without (a user's controller: the core's generic Python path).
    """
    if controller is None:
        return CTRL_NONE, np.zeros(N_GAINS), (), None
    form_of = getattr(controller, "kernel_form", None)
    form = form_of() if callable(form_of) else None
    if form is None:
        raise TypeError(f"no compiled kernel for controller {controller!r}")
    model = None if form.model_params is None else pack_params(form.model_params)
    return int(form.law), np.asarray(form.gains, dtype=np.float64), tuple(form.tables), model


def fuzzy_table(fz_in: NDArray[np.float64], fz_out: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per joint and rule the coefficients of the fuzzy law's set evaluation: (3, 5, 9).

    Input trapezoid ``[a, b, c, d]`` (cm): ``a, d`` and the left/right ramps
    ``L = (x - a) il + sl``, ``R = (d - x) ir + sr`` (a vertical edge has ``il = 0,
    sl = 1``). Output triangle ``[a, b, c]``: full area ``A0``, apex ``b`` and
    ``(R - L)/3`` of its widths (the centroid formula of :mod:`pdr_gym.controllers.fuzzy`).
    """
    t = np.zeros((3, 5, _FZW))
    for j in range(3):
        for k in range(5):
            a, b, c, d = fz_in[j, k]
            oa, ob, oc = fz_out[j, k]
            lw, rw = ob - oa, oc - ob
            t[j, k] = [a, d, 1.0 / (b - a) if b > a else 0.0, 0.0 if b > a else 1.0,
                       1.0 / (d - c) if d > c else 0.0, 0.0 if d > c else 1.0,
                       0.5 * (lw + rw), ob, (rw - lw) / 3.0]
    return t


def fuzzy_ramps_bound(table: NDArray[np.float64], lo: float, hi: float) -> bool:
    """Whether each input trapezoid of a :func:`fuzzy_table` is zero outside its range ``[a, d]`` by its ramps alone, or
    its range reaches the universe's end ``lo`` / ``hi`` (cm) that the error is clipped to, on both sides.

    Then the membership ``h = min(L, R, 1)`` is positive only inside ``[a, d]``, and the kernel's fuzzy law
    (:func:`pdr_gym.servo_kernels._fuzzy_blk`) tests ``h > 0`` alone instead of ``a <= x <= d and h > 0``: the same
    memberships to the bit, in fewer instructions. A sloped left ramp (``sl = 0``, ``il > 0``) is negative at every
    ``x < a``, exactly: ``x - a`` is negative (a difference of two unequal doubles is never zero) and so is its
    rounded product with ``il`` (or -0, which is not positive either); likewise a sloped right ramp beyond ``d``. A
    vertical edge (``il = 0, sl = 1``) is 1 outside too, so its side needs ``a <= lo`` (``d >= hi`` on the right),
    where no clipped error lies beyond it. The paper's sets (its shoulders' vertical edges at the universe's ends)
    qualify."""
    t = np.asarray(table, dtype=np.float64).reshape(-1, _FZW)
    a, d, il, sl, ir, sr = (t[:, c] for c in range(6))
    left = ((sl == 0.0) & (il > 0.0)) | (a <= lo)
    right = ((sr == 0.0) & (ir > 0.0)) | (d >= hi)
    return bool(np.all(left & right))


def fuzzy_sample_table(sample_x: NDArray[np.float64], sample_mu: NDArray[np.float64]) -> NDArray[np.float64]:
    """The sampled centroid's table (3, M, 6) ``[x, mu_1 .. mu_5]`` per joint and kept sample.

    From :attr:`FuzzyController.sample_x` (3, M) and ``sample_mu`` (3, 5, M)
    (:func:`pdr_gym.controllers.fuzzy.sample_coefficients`).
    """
    return np.ascontiguousarray(np.concatenate([sample_x[:, :, None], np.transpose(sample_mu, (0, 2, 1))], axis=2))


def pack_task(error_scale: float, action_cost: float, max_step_cost: float, termination_penalty: float, obs_clip: float,
              pos_scale: float, vel_scale: float, acc_scale: float, force_scale: float,
              integrator: str = "rk4", integrator_substeps: int = 1, action_rate_cost: float = 0.0,
              cost_shape: str = "quadratic", obs_previous_action: bool = False) -> NDArray[np.float64]:
    """The task's constants (:data:`TASK`): reward and observation scales (SI), the integrator, the cost's form,
    whether the observation carries the previous action (at columns 22-24)."""
    return TASK.pack(error_scale=error_scale, action_cost=action_cost, max_step_cost=max_step_cost,
                     termination_penalty=termination_penalty, obs_clip=obs_clip, pos_scale=pos_scale, vel_scale=vel_scale,
                     acc_scale=acc_scale, force_scale=force_scale, method=float(METHODS[integrator]),
                     n_int=float(integrator_substeps), action_rate_cost=action_rate_cost,
                     cost_shape=float(COST_SHAPES[cost_shape]), prev_obs=float(obs_previous_action))


def pack_constants(controller: object | None, task: NDArray[np.float64], dt: float, n_sub: int, min_elevation: float,
                   residual_scale: float, meas_ring: int = 1, cmd_ring: int = 1,
                   perturbed: bool = False,
                   bandwidth_ratio: float = 1.0, bandwidth_beta: float = 1.0) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """The shared constant vector ``C`` (:data:`C_LAYOUT`) of a batch and the controller's model row (or None).

    Args:
        controller: a controller with a compiled form, or None (:func:`pack_controller`).
        task: :func:`pack_task`. dt: plant step (s); n_sub: plant steps per agent step.
        min_elevation: singularity threshold on the smallest leg elevation.
        residual_scale: N per action unit.
        meas_ring, cmd_ring: lengths of the delay ring buffers held in ``X`` after :data:`NX`.
        perturbed: the servo loop has perturbations (noise, filter, delays, lag), so the
            measurement and actuation stages run.
        bandwidth_ratio: above 1, ``action_mode="bandwidth"``: action ``a`` scales each joint's
            feedback bandwidth of the PD or computed-torque baseline by ``s = bandwidth_ratio**a``
            (gains ``kp s^2``, ``kd s``); 1: the action is the residual force.
        bandwidth_beta: in (0, 1], the low-pass coefficient of ``ln s`` per agent step,
            ``ln s <- ln s + beta (a ln ratio - ln s)`` (1: ``s`` follows the action at once).
    """
    cid, gains, tables, model_row = pack_controller(controller)
    C = np.zeros(NC)
    C[C_CTRL] = cid
    C[C_DT] = dt
    C[C_NSUB] = n_sub
    C[C_MINEL] = min_elevation
    C[C_RSCALE] = residual_scale
    C[C_OWNRES] = 1.0
    C[C_HM] = meas_ring
    C[C_HC] = cmd_ring
    C[C_PERTURB] = float(perturbed)
    C[C_LOGBW] = math.log(bandwidth_ratio)
    C[C_BWBETA] = bandwidth_beta
    C[C_TASK] = task
    C[C_GAINS:C_GAINS + len(gains)] = gains
    # the fuzzy law's tables: the rule table, then (sampled centroid) the samples after NC
    C[C_LAYOUT.cols("fuzzy")] = (tables[0] if tables else fuzzy_table(np.zeros((3, 5, 4)), np.zeros((3, 5, 3)))).ravel()
    if cid == CTRL_FUZZY:
        C[C_FZRB] = float(fuzzy_ramps_bound(C[C_LAYOUT.cols("fuzzy")], C[C_FZLO], C[C_FZHI]))
    if cid == CTRL_FUZZY and C[C_FZSAMPLED] != 0.0:
        C = np.concatenate([C, tables[1].ravel()])
    return C, model_row


# --------------------------------------------------------------------- the block's scratch rows
# A block of n robots lives in a scratch array W (NW, n): one row per quantity, one column
# (lane) per robot, so that each loop of the kernels runs over contiguous rows and vectorises.
W_LAYOUT = Layout((
    ("d", (3,)), ("v", (3,)), ("t", ()), ("u", (3,)), ("f", (3,)),  # state (m, m/s, s), residual (N), platform force (N)
    ("e", (3,)), ("m", (3,)), ("sf", (3,)), ("q", (3,)), ("alive", ()), ("st", ()),  # sums of e^2, max |e|, sums of Q^2, applied Q, status
    ("r", (3,)), ("rv", (3,)), ("ra", (3,)),  # reference
    ("sg0", ()), ("sg1", ()), ("sgt", ()), ("sgq", (3,)), ("sgd", (3,)),  # its segment: start, end, length (s), start point, increment (m)
    ("sgb", (3,)),  # the quintic's basis at the lane's time (position, velocity, acceleration)
    ("seg", ()),  # the segment's index (Z_SEG, the segment search's hint: read by the gather, written back by the finish)
    ("rh", (3,)), ("rhv", (3,)),  # the reference reference_delay ago (position, velocity): the PD / CT feedback's
    ("y", (3,)), ("yv", (3,)),  # measured state (adjacent: the perturbed loop treats them as 6 rows)
    ("b", (3,)), ("bok", ()), ("qc", (3,)),  # baseline force and its validity, the command (saturated)
    ("sd", (3,)), ("sv", (3,)), ("ka", (3,)), ("ks", (6,)),  # RK4 stage state, its acceleration, the sums of the k's
    ("nd", (3,)), ("nv", (3,)), ("ok", ()), ("el", ()), ("fr", (3,)),  # new state, validity, elevation, Coulomb friction
    ("leg", (9,)),  # the pose check's leg vectors u_i = P - S_i (m; u_0, u_1, u_2), for the next plant step's first acceleration
    ("mf", ()), ("mu", ()),  # masks of the step: the force counts (1 / 0), the new state is taken
    ("iv", (3,)), ("ia", (3,)),  # inverse dynamics: velocity and acceleration
    ("g", (3,)),  # the scale s of each joint's feedback bandwidth (X's gain; 1 unless action_mode "bandwidth")
    ("p", (N_PARAMS,)), ("mp", (N_PARAMS,)),  # plant parameters, then the controller's model parameters
))
(W_D, W_V, W_T, W_U, W_F, W_E, W_M, W_SF, W_Q, W_ALIVE, W_ST, W_R, W_RV, W_RA, W_SG0, W_SG1, W_SGT, W_SGQ, W_SGD, W_SGB, W_SEG, W_RH, W_RHV, W_Y, W_YV, W_B, W_BOK, W_QC,
 W_SD, W_SV, W_KA, W_KS, W_ND, W_NV, W_OK, W_EL, W_FR, W_LEG, W_MF, W_MU, W_IV, W_IA, W_G, W_P, W_MP) = W_LAYOUT.start(*W_LAYOUT.names)
NW = W_LAYOUT.width
assert W_YV == W_Y + 3


# --------------------------------------------------------------------- the named views, typed
class LayoutFields:
    """Typed declarations of the named views of a batch: one attribute per field of :func:`x_layout`,
    :data:`Z_LAYOUT` and :func:`r_layout`, shaped ``(N, *shape)`` (``(N,)`` for ``()``).

    Declarations only (for type checkers and readers; nothing at run time):
    :class:`pdr_gym.envs.core.CoreState` holds these fields as views of ``X``, ``Z``, ``R``
    (:meth:`Layout.views`) and :class:`pdr_gym.envs.core.TrackingCore` forwards them
    (``core.d`` is ``core.state.d``). Units as in the tables above.
    """

    # X (float64): the state, the step's results, the servo-loop perturbations, the delay rings
    d: NDArray[np.float64]
    v: NDArray[np.float64]
    t: NDArray[np.float64]
    err_now: NDArray[np.float64]
    base_force: NDArray[np.float64]
    applied: NDArray[np.float64]
    residual: NDArray[np.float64]
    sq_err: NDArray[np.float64]
    max_err: NDArray[np.float64]
    sq_force: NDArray[np.float64]
    push: NDArray[np.float64]
    action: NDArray[np.float64]
    reward: NDArray[np.float64]
    duration: NDArray[np.float64]
    prev_action: NDArray[np.float64]
    err_int: NDArray[np.float64]
    act_mean: NDArray[np.float64]
    gain: NDArray[np.float64]
    sigma_pos: NDArray[np.float64]
    sigma_vel: NDArray[np.float64]
    sigma_act: NDArray[np.float64]
    lag: NDArray[np.float64]
    filter_alpha: NDArray[np.float64]
    q_act: NDArray[np.float64]
    filter_state: NDArray[np.float64]
    hist_meas: NDArray[np.float64]
    hist_cmd: NDArray[np.float64]
    # Z (int64): status, counters, episode flags, delays, ring head, segment, scratch
    status: NDArray[np.int64]
    steps: NDArray[np.int64]
    max_steps: NDArray[np.int64]
    nseg: NDArray[np.int64]
    term: NDArray[np.int64]
    trunc: NDArray[np.int64]
    meas_delay: NDArray[np.int64]
    cmd_delay: NDArray[np.int64]
    ring_head: NDArray[np.int64]
    segment: NDArray[np.int64]
    order: NDArray[np.int64]
    # R (float64): plant and controller-model parameter rows, via points, knot times
    plant: NDArray[np.float64]
    model: NDArray[np.float64]
    via: NDArray[np.float64]
    knots: NDArray[np.float64]


assert tuple(LayoutFields.__annotations__) == (*x_layout(1, 1).names, *Z_LAYOUT.names, *r_layout(1).names), \
    "LayoutFields must declare every field of x_layout, Z_LAYOUT and r_layout, in their order"
