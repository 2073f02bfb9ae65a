"""The fused servo loop: plant, reference and built-in baseline in one compiled kernel.

The readable numpy model (:mod:`pdr_gym.kinematics`, :mod:`pdr_gym.dynamics`,
:mod:`pdr_gym.controllers`) is the reference. Stepping it costs a few hundred
numpy calls per plant step, which dominates at any batch size the environment
uses, so the environment's hot path runs this module instead: the same
equations written once more as loops over blocks of robots, compiled with
numba (``cache=True``), with no allocation per plant step. Tests compare it against
the numpy model to 1e-9.

One call of :func:`servo_steps` validates and takes the agents' actions, then
advances every stepping robot by ``n_sub`` plant steps of ``dt`` s. At each
plant step it evaluates the quintic reference at ``t_k``, the baseline
controller on the measured state, adds the agent's residual force (held over
the agent step), saturates, and integrates the rigid body with friction by RK4
(force held over the plant step). It accumulates the squared tracking error
and squared applied force (RMSE and effort at the plant rate) and checks the
state: a robot that leaves its travel limits, approaches a singular pose or
loses assembly stops integrating (its state is frozen at the last valid step,
never NaN) and gets a status code. Then it writes reward, episode flags and
observation.

Structure of arrays
-------------------
The stepping robots are processed in blocks of :data:`BLOCK` lanes. A block
lives in a scratch array ``W`` (one row per quantity, one column per robot),
and each stage of a plant step (reference, baseline, saturation, the four RK4
stages, the pose check, the masked state update) is a branch-free loop over
the lanes, which LLVM vectorises (AVX2/AVX-512: 4-8 robots per instruction).
A robot that stops keeps its lane but no longer updates. The servo-loop
perturbations (noise, filter, delays, lag) are per-lane loops that run only
when configured. Batches of up to :data:`SERIAL_MAX` robots run in a serial
build (a parallel launch costs ~1.5 us); larger ones run their blocks in
parallel (``prange``).

Packed arrays
-------------
The batch lives in four arrays so that a call converts few arguments (this
matters at N = 1): ``X`` (per-robot float64 state, :func:`x_layout`), ``Z``
(per-robot int64 counters, :data:`Z_LAYOUT`), ``R`` (per-robot constants: plant and
controller-model parameters, via points and knot times, :func:`r_layout`)
and ``C`` (constants shared by the batch: controller, task, integrator,
:data:`C_LAYOUT`, :func:`pack_constants`). Each layout, and the block's scratch rows
(:data:`W_LAYOUT`), is one table of ``(name, shape)`` (:class:`Layout`); the
compile-time column constants (``X_*``, ``Z_*``, ``C_*``, ``W_*``) are looked up in
it by name, and :class:`pdr_gym.envs.core.TrackingCore` reads and writes the
batch only through the named views it makes of the same tables.

The baseline's compiled form comes from the controller itself
(:meth:`pdr_gym.controllers.Controller.kernel_form`): a law id (``CTRL_*``), its
gains, tables and model parameters; this module imports no controller class.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

from pdr_gym import _compile_notice  # noqa: F401  (says so on stderr when the kernels compile: a cold cache)
from pdr_gym.params import RobotParams
from pdr_gym.units import CM

_M_TO_CM = 1.0 / CM  # the fuzzy controller's universe is in cm (pdr_gym.units)

__all__ = [
    "Layout",
    "PARAMS",
    "x_layout",
    "Z_LAYOUT",
    "C_LAYOUT",
    "W_LAYOUT",
    "N_PARAMS",
    "pack_params",
    "pack_controller",
    "pack_constants",
    "r_layout",
    "servo_steps",
    "kernel_for",
    "CTRL_NONE",
    "CTRL_FUZZY",
    "CTRL_PD",
    "CTRL_CT",
    "STATUS_OK",
    "STATUS_JOINT_LIMIT",
    "STATUS_SINGULAR",
    "STATUS_DIVERGED",
    "STATUS_NAMES",
]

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
METHOD_RK4, METHOD_EULER = 0, 1
#: Integrators of the plant by name (the env's ``integrator=`` option).
METHODS = {"rk4": METHOD_RK4, "euler": METHOD_EULER}

_COS = np.cos(np.arange(3) * 2.0 * np.pi / 3.0)
_SIN = np.sin(np.arange(3) * 2.0 * np.pi / 3.0)
_C0, _C1, _C2 = float(_COS[0]), float(_COS[1]), float(_COS[2])
_S0, _S1, _S2 = float(_SIN[0]), float(_SIN[1]), float(_SIN[2])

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
        # servo-loop perturbations: noise std of the measured position (m), velocity (m/s) and of the actuator
        # force (N); first-order actuator lag (s); measurement low-pass coefficient (0 = off); the lag's and the
        # filter's states
        ("sigma_pos", ()), ("sigma_vel", ()), ("sigma_act", ()), ("lag", ()), ("filter_alpha", ()),
        ("q_act", (3,)), ("filter_state", (MEAS_W,)),
        ("hist_meas", (meas_ring, MEAS_W)), ("hist_cmd", (cmd_ring, CMD_W)),  # delay rings
    ))


(X_D, X_V, X_T, X_ERR, X_BASE, X_APPL, X_RES, X_SQE, X_MAXE, X_SQF, X_PUSH, X_ACT, X_REW, X_DUR, X_PREV,
 X_SIGP, X_SIGV, X_SIGA, X_LAG, X_FALPHA, X_QACT, X_FILT) = x_layout(0, 0).start(
    "d", "v", "t", "err_now", "base_force", "applied", "residual", "sq_err", "max_err", "sq_force", "push", "action",
    "reward", "duration", "prev_action", "sigma_pos", "sigma_vel", "sigma_act", "lag", "filter_alpha", "q_act",
    "filter_state")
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
PD_GAINS = Layout((("kp", (3,)), ("kd", (3,)), ("compensation", ())))
N_GAINS = max(FUZZY_GAINS.width, PD_GAINS.width)
#: The task's constants (:func:`pack_task`), in this order.
TASK = Layout((("error_scale", ()), ("action_cost", ()), ("max_step_cost", ()), ("termination_penalty", ()),
               ("obs_clip", ()), ("pos_scale", ()), ("vel_scale", ()), ("acc_scale", ()), ("force_scale", ()),
               ("method", ()), ("n_int", ()), ("action_rate_cost", ()), ("cost_shape", ())))
#: Shapes of the per-step tracking cost, of ``m = mean(e^2) / error_scale^2`` (:func:`pack_task`).
COST_SHAPES = {"quadratic": 0, "log": 1, "huber": 2}
#: The shared constants ``C`` of a batch (:func:`pack_constants`); the sampled centroid's table (3 joints x M
#: samples x [x, mu_1 .. mu_5]) follows the fixed part: C has NC + 18 M entries then.
C_LAYOUT = Layout((("ctrl", ()), ("dt", ()), ("n_sub", ()), ("min_elevation", ()), ("residual_scale", ()),
                   ("own_residual", ()), ("meas_ring", ()), ("cmd_ring", ()), ("perturbed", ()),
                   *TASK.fields, ("gains", (N_GAINS,)), ("fuzzy", (3, 5, _FZW))))
NC = C_LAYOUT.width
(C_CTRL, C_DT, C_NSUB, C_MINEL, C_RSCALE, C_OWNRES, C_HM, C_HC, C_PERTURB,
 C_ERR, C_ACTC, C_MAXC, C_PEN, C_CLIP, C_POS, C_VEL, C_ACC, C_FORCE, C_METHOD, C_NINT, C_RATEC, C_SHAPE,
 C_GAINS, C_FZ) = C_LAYOUT.start(*C_LAYOUT.names)
C_TASK = C_LAYOUT.span(TASK.names[0], TASK.names[-1])
C_FZGAIN, C_FZLO, C_FZHI, C_FZSAMPLED, C_FZM = (C_GAINS + o for o in FUZZY_GAINS.start(*FUZZY_GAINS.names))
C_KP, C_KD, C_COMP = (C_GAINS + o for o in PD_GAINS.start(*PD_GAINS.names))
C_FZS = NC
#: Robots per block (lanes of the vectorised loops).
BLOCK = 64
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


def fuzzy_sample_table(sample_x: NDArray[np.float64], sample_mu: NDArray[np.float64]) -> NDArray[np.float64]:
    """The sampled centroid's table (3, M, 6) ``[x, mu_1 .. mu_5]`` per joint and kept sample.

    From :attr:`FuzzyController.sample_x` (3, M) and ``sample_mu`` (3, 5, M)
    (:func:`pdr_gym.controllers.fuzzy.sample_coefficients`).
    """
    return np.ascontiguousarray(np.concatenate([sample_x[:, :, None], np.transpose(sample_mu, (0, 2, 1))], axis=2))


def pack_task(error_scale: float, action_cost: float, max_step_cost: float, termination_penalty: float, obs_clip: float,
              pos_scale: float, vel_scale: float, acc_scale: float, force_scale: float,
              integrator: str = "rk4", integrator_substeps: int = 1, action_rate_cost: float = 0.0,
              cost_shape: str = "quadratic") -> NDArray[np.float64]:
    """The task's constants (:data:`TASK`): reward and observation scales (SI), the integrator, the cost's form."""
    return TASK.pack(error_scale=error_scale, action_cost=action_cost, max_step_cost=max_step_cost,
                     termination_penalty=termination_penalty, obs_clip=obs_clip, pos_scale=pos_scale, vel_scale=vel_scale,
                     acc_scale=acc_scale, force_scale=force_scale, method=float(METHODS[integrator]),
                     n_int=float(integrator_substeps), action_rate_cost=action_rate_cost,
                     cost_shape=float(COST_SHAPES[cost_shape]))


def pack_constants(controller: object | None, task: NDArray[np.float64], dt: float, n_sub: int, min_elevation: float,
                   residual_scale: float, meas_ring: int = 1, cmd_ring: int = 1,
                   perturbed: bool = False) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """The shared constant vector ``C`` (:data:`C_LAYOUT`) of a batch and the controller's model row (or None).

    Args:
        controller: a controller with a compiled form, or None (:func:`pack_controller`).
        task: :func:`pack_task`. dt: plant step (s); n_sub: plant steps per agent step.
        min_elevation: singularity threshold on the smallest leg elevation.
        residual_scale: N per action unit.
        meas_ring, cmd_ring: lengths of the delay ring buffers held in ``X`` after :data:`NX`.
        perturbed: the servo loop has perturbations (noise, filter, delays, lag), so the
            measurement and actuation stages run.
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
    C[C_TASK] = task
    C[C_GAINS:C_GAINS + len(gains)] = gains
    # the fuzzy law's tables: the rule table, then (sampled centroid) the samples after NC
    C[C_LAYOUT.cols("fuzzy")] = (tables[0] if tables else fuzzy_table(np.zeros((3, 5, 4)), np.zeros((3, 5, 3)))).ravel()
    if cid == CTRL_FUZZY and C[C_FZSAMPLED] != 0.0:
        C = np.concatenate([C, tables[1].ravel()])
    return C, model_row


# --------------------------------------------------------------------- compiled code
_FM = {"contract", "nsz", "arcp"}  # FMA contraction, reciprocals; no assumptions about NaN/inf
_jit = nb.njit(cache=True, fastmath=_FM, nogil=True, error_model="numpy")
_inline = nb.njit(cache=True, fastmath=_FM, nogil=True, error_model="numpy", inline="always")


# --------------------------------------------------------------------- the block's scratch rows
# A block of n robots lives in a scratch array W (NW, n): one row per quantity, one column
# (lane) per robot, so that each loop below runs over contiguous rows and vectorises.
W_LAYOUT = Layout((
    ("d", (3,)), ("v", (3,)), ("t", ()), ("u", (3,)), ("f", (3,)),  # state (m, m/s, s), residual (N), platform force (N)
    ("e", (3,)), ("m", (3,)), ("sf", (3,)), ("q", (3,)), ("alive", ()), ("st", ()),  # sums of e^2, max |e|, sums of Q^2, applied Q, status
    ("r", (3,)), ("rv", (3,)), ("ra", (3,)),  # reference
    ("y", (3,)), ("yv", (3,)),  # measured state (adjacent: the perturbed loop treats them as 6 rows)
    ("b", (3,)), ("bok", ()), ("qc", (3,)),  # baseline force and its validity, the command (saturated)
    ("sd", (3,)), ("sv", (3,)), ("ka", (3,)), ("ks", (6,)),  # RK4 stage state, its acceleration, the sums of the k's
    ("nd", (3,)), ("nv", (3,)), ("ok", ()), ("el", ()), ("fr", (3,)),  # new state, validity, elevation, Coulomb friction
    ("iv", (3,)), ("ia", (3,)),  # inverse dynamics: velocity and acceleration
    ("p", (N_PARAMS,)), ("mp", (N_PARAMS,)),  # plant parameters, then the controller's model parameters
))
(W_D, W_V, W_T, W_U, W_F, W_E, W_M, W_SF, W_Q, W_ALIVE, W_ST, W_R, W_RV, W_RA, W_Y, W_YV, W_B, W_BOK, W_QC,
 W_SD, W_SV, W_KA, W_KS, W_ND, W_NV, W_OK, W_EL, W_FR, W_IV, W_IA, W_P, W_MP) = W_LAYOUT.start(*W_LAYOUT.names)
NW = W_LAYOUT.width
assert W_YV == W_Y + 3


@_inline
def platform_s(rho, Lk, loff, d0, d1, d2):
    """Forward kinematics of one robot (eqs 8-14): ``ok``, the platform centre ``P`` and the link-sphere centres.

    The line of the two radical planes, ``P = P0 + t n`` with ``n = (S_2 - S_1) x
    (S_3 - S_1)``, meets the first sphere at the lower root (platform below the
    carriages); ``ok`` is False when the legs cannot close. Returns ``ok, Px, Py, Pz``
    and the centres ``S_i = (c_ix, c_iy, z_i)``. Branch-free, inlined. The one compiled
    forward kinematics: the kernel's pose (:func:`_pose_s`, :func:`elevation_s`) and the random
    trajectories' acceptance test (:func:`pdr_gym.trajectory._admissible_compiled`) use it.
    """
    c0x, c0y = rho * _C0, rho * _S0
    c1x, c1y = rho * _C1, rho * _S1
    c2x, c2y = rho * _C2, rho * _S2
    z0 = loff + d0
    z1 = loff + d1
    z2 = loff + d2
    a2x, a2y, a2z = c1x - c0x, c1y - c0y, z1 - z0
    a3x, a3y, a3z = c2x - c0x, c2y - c0y, z2 - z0
    b2 = 0.5 * (z1 * z1 - z0 * z0)
    b3 = 0.5 * (z2 * z2 - z0 * z0)
    nx = a2y * a3z - a2z * a3y
    ny = a2z * a3x - a2x * a3z
    nz = a2x * a3y - a2y * a3x
    nn = nx * nx + ny * ny + nz * nz
    inv_nn = 1.0 / nn
    P0x = (b2 * (a3y * nz - a3z * ny) + b3 * (ny * a2z - nz * a2y)) * inv_nn
    P0y = (b2 * (a3z * nx - a3x * nz) + b3 * (nz * a2x - nx * a2z)) * inv_nn
    P0z = (b2 * (a3x * ny - a3y * nx) + b3 * (nx * a2y - ny * a2x)) * inv_nn
    ex, ey, ez = P0x - c0x, P0y - c0y, P0z - z0
    ne = nx * ex + ny * ey + nz * ez
    disc = ne * ne - nn * (ex * ex + ey * ey + ez * ez - Lk * Lk)
    ok = disc > 0.0
    disc = disc if ok else 0.0
    sg = 1.0 if nz > 0.0 else -1.0
    t = (-ne - sg * math.sqrt(disc)) * inv_nn
    return ok, P0x + t * nx, P0y + t * ny, P0z + t * nz, c0x, c0y, c1x, c1y, c2x, c2y, z0, z1, z2


@_inline
def _pose_s(rho, Lk, loff, d0, d1, d2):
    """Forward kinematics of one robot (:func:`platform_s`): ``ok``, ``Jp^{-1}`` (9, column-wise), leg z-components.

    The columns of ``Jp^{-1}`` (rows of ``Jp`` are the leg vectors ``u_i = P - S_i``) are the
    cross products ``u_1 x u_2``, ``u_2 x u_0``, ``u_0 x u_1`` over ``det Jp``.
    Branch-free, inlined into the lane loops.
    """
    ok, Px, Py, Pz, c0x, c0y, c1x, c1y, c2x, c2y, z0, z1, z2 = platform_s(rho, Lk, loff, d0, d1, d2)
    u0x, u0y, u0z = Px - c0x, Py - c0y, Pz - z0
    u1x, u1y, u1z = Px - c1x, Py - c1y, Pz - z1
    u2x, u2y, u2z = Px - c2x, Py - c2y, Pz - z2
    k0x = u1y * u2z - u1z * u2y
    k0y = u1z * u2x - u1x * u2z
    k0z = u1x * u2y - u1y * u2x
    k1x = u2y * u0z - u2z * u0y
    k1y = u2z * u0x - u2x * u0z
    k1z = u2x * u0y - u2y * u0x
    k2x = u0y * u1z - u0z * u1y
    k2y = u0z * u1x - u0x * u1z
    k2z = u0x * u1y - u0y * u1x
    inv = 1.0 / (u0x * k0x + u0y * k0y + u0z * k0z)
    return (ok, k0x * inv, k0y * inv, k0z * inv, k1x * inv, k1y * inv, k1z * inv, k2x * inv, k2y * inv, k2z * inv,
            u0z, u1z, u2z)


@_inline
def elevation_s(rho, Lk, loff, d0, d1, d2):
    """``ok`` (the legs close) and the smallest leg elevation ``-max(uz_i) / L`` (sine of the link angle) of one pose."""
    ok, _px, _py, Pz, _c0x, _c0y, _c1x, _c1y, _c2x, _c2y, z0, z1, z2 = platform_s(rho, Lk, loff, d0, d1, d2)
    return ok, -max(Pz - z0, max(Pz - z1, Pz - z2)) / Lk


@_inline
def _jacobian_s(rho, Lk, loff, d0, d1, d2, v0, v1, v2):
    """``ok``, the Jacobian ``J = Jp^{-1} diag(uz)`` (9, column-wise: P_dot = J d_dot, eq 21 corrected), ``Jp^{-1} w``.

    ``w_i = |P_dot - d_dot_i e_z|^2`` are the velocity terms of the differentiated
    constraints, so ``P_ddot = J d_ddot - Jp^{-1} w``.
    """
    ok, k0x, k0y, k0z, k1x, k1y, k1z, k2x, k2y, k2z, u0z, u1z, u2z = _pose_s(rho, Lk, loff, d0, d1, d2)
    J0, J1, J2 = k0x * u0z, k0y * u0z, k0z * u0z
    J3, J4, J5 = k1x * u1z, k1y * u1z, k1z * u1z
    J6, J7, J8 = k2x * u2z, k2y * u2z, k2z * u2z
    Pdx = J0 * v0 + J3 * v1 + J6 * v2
    Pdy = J1 * v0 + J4 * v1 + J7 * v2
    Pdz = J2 * v0 + J5 * v1 + J8 * v2
    s = Pdx * Pdx + Pdy * Pdy + Pdz * Pdz
    w0 = s - 2.0 * Pdz * v0 + v0 * v0
    w1 = s - 2.0 * Pdz * v1 + v1 * v1
    w2 = s - 2.0 * Pdz * v2 + v2 * v2
    return (ok, J0, J1, J2, J3, J4, J5, J6, J7, J8, k0x * w0 + k1x * w1 + k2x * w2, k0y * w0 + k1y * w1 + k2y * w2,
            k0z * w0 + k1z * w1 + k2z * w2)


@_jit
def _accel_blk(W, n, coulomb):
    """Plant acceleration (m/s^2) of every lane at the stage state (W_SD, W_SV) for the command W_QC into W_KA.

    ANDs the lanes' validity into W_OK. All rows are compile-time constants, so
    LLVM proves the lanes independent and vectorises the loop.

    The reduced joint-space form of the Lagrange equations (multipliers
    eliminated; :func:`pdr_gym.dynamics.forward_dynamics`):
    ``(m I + M J^T J) a = Q + f - m g - M J^T (g e_z - Jp^{-1} w) + J^T F`` with
    ``J = Jp^{-1} diag(uz)`` (eq 21 corrected) and ``w_i = |P_dot - d_dot_i e_z|^2``.
    The forward kinematics (eqs 8-14) intersect the line of the two radical planes
    with the first sphere; a lane whose legs cannot close gets ``W_OK = 0``.
    """
    P = W_P
    sd, sv, dst = W_SD, W_SV, W_KA
    if coulomb:
        for j in range(n):
            fc, veps = W[(P + _FC) * BLOCK + j], W[(P + _VEPS) * BLOCK + j]
            W[(W_FR) * BLOCK + j] = -fc * math.tanh(W[(sv) * BLOCK + j] / veps)
            W[(W_FR + 1) * BLOCK + j] = -fc * math.tanh(W[(sv + 1) * BLOCK + j] / veps)
            W[(W_FR + 2) * BLOCK + j] = -fc * math.tanh(W[(sv + 2) * BLOCK + j] / veps)
    for j in range(n):
        rho, Lk, loff = W[(P + _RHO) * BLOCK + j], W[(P + _L) * BLOCK + j], W[(P + _LOFF) * BLOCK + j]
        m, M, g, b = W[(P + _MC) * BLOCK + j], W[(P + _MP) * BLOCK + j], W[(P + _G) * BLOCK + j], W[(P + _B) * BLOCK + j]
        d0, d1, d2 = W[(sd) * BLOCK + j], W[(sd + 1) * BLOCK + j], W[(sd + 2) * BLOCK + j]
        v0, v1, v2 = W[(sv) * BLOCK + j], W[(sv + 1) * BLOCK + j], W[(sv + 2) * BLOCK + j]
        ok, J0, J1, J2, J3, J4, J5, J6, J7, J8, jw0, jw1, jw2 = _jacobian_s(rho, Lk, loff, d0, d1, d2, v0, v1, v2)
        xx, xy, xz = -jw0, -jw1, g - jw2
        # ---- right-hand side and the 3x3 solve
        Fx, Fy, Fz = W[(W_F) * BLOCK + j], W[(W_F + 1) * BLOCK + j], W[(W_F + 2) * BLOCK + j]
        r0 = W[(W_QC) * BLOCK + j] - b * v0 + W[(W_FR) * BLOCK + j] - m * g - M * (J0 * xx + J1 * xy + J2 * xz) + (J0 * Fx + J1 * Fy + J2 * Fz)
        r1 = W[(W_QC + 1) * BLOCK + j] - b * v1 + W[(W_FR + 1) * BLOCK + j] - m * g - M * (J3 * xx + J4 * xy + J5 * xz) + (J3 * Fx + J4 * Fy + J5 * Fz)
        r2 = W[(W_QC + 2) * BLOCK + j] - b * v2 + W[(W_FR + 2) * BLOCK + j] - m * g - M * (J6 * xx + J7 * xy + J8 * xz) + (J6 * Fx + J7 * Fy + J8 * Fz)
        A00 = m + M * (J0 * J0 + J1 * J1 + J2 * J2)
        A11 = m + M * (J3 * J3 + J4 * J4 + J5 * J5)
        A22 = m + M * (J6 * J6 + J7 * J7 + J8 * J8)
        A01 = M * (J0 * J3 + J1 * J4 + J2 * J5)
        A02 = M * (J0 * J6 + J1 * J7 + J2 * J8)
        A12 = M * (J3 * J6 + J4 * J7 + J5 * J8)
        c00 = A11 * A22 - A12 * A12
        c01 = A02 * A12 - A01 * A22
        c02 = A01 * A12 - A02 * A11
        c11 = A00 * A22 - A02 * A02
        c12 = A01 * A02 - A00 * A12
        c22 = A00 * A11 - A01 * A01
        inv = 1.0 / (A00 * c00 + A01 * c01 + A02 * c02)
        W[(dst) * BLOCK + j] = (c00 * r0 + c01 * r1 + c02 * r2) * inv
        W[(dst + 1) * BLOCK + j] = (c01 * r0 + c11 * r1 + c12 * r2) * inv
        W[(dst + 2) * BLOCK + j] = (c02 * r0 + c12 * r1 + c22 * r2) * inv
        W[(W_OK) * BLOCK + j] = W[(W_OK) * BLOCK + j] if ok else 0.0


@_jit
def _invdyn_blk(W, n):
    """Rigid-body joint forces Q (N) of the controller's model (W_MP) at (W_Y, W_IV) for accelerations W_IA.

    ``Q_i = m (a_i + g) + M J_i^T (J a - Jp^{-1} w + g e_z)`` (no friction).
    Writes W_B and W_BOK.
    """
    pr, sd, sv, sa, dst = W_MP, W_Y, W_IV, W_IA, W_B
    for j in range(n):
        rho, Lk, loff = W[(pr + _RHO) * BLOCK + j], W[(pr + _L) * BLOCK + j], W[(pr + _LOFF) * BLOCK + j]
        m, M, g = W[(pr + _MC) * BLOCK + j], W[(pr + _MP) * BLOCK + j], W[(pr + _G) * BLOCK + j]
        d0, d1, d2 = W[(sd) * BLOCK + j], W[(sd + 1) * BLOCK + j], W[(sd + 2) * BLOCK + j]
        v0, v1, v2 = W[(sv) * BLOCK + j], W[(sv + 1) * BLOCK + j], W[(sv + 2) * BLOCK + j]
        a0, a1, a2 = W[(sa) * BLOCK + j], W[(sa + 1) * BLOCK + j], W[(sa + 2) * BLOCK + j]
        ok, J0, J1, J2, J3, J4, J5, J6, J7, J8, jw0, jw1, jw2 = _jacobian_s(rho, Lk, loff, d0, d1, d2, v0, v1, v2)
        yx = J0 * a0 + J3 * a1 + J6 * a2 - jw0
        yy = J1 * a0 + J4 * a1 + J7 * a2 - jw1
        yz = J2 * a0 + J5 * a1 + J8 * a2 - jw2 + g
        W[(dst) * BLOCK + j] = m * (a0 + g) + M * (J0 * yx + J1 * yy + J2 * yz)
        W[(dst + 1) * BLOCK + j] = m * (a1 + g) + M * (J3 * yx + J4 * yy + J5 * yz)
        W[(dst + 2) * BLOCK + j] = m * (a2 + g) + M * (J6 * yx + J7 * yy + J8 * yz)
        W[(W_BOK) * BLOCK + j] = 1.0 if ok else 0.0


@_jit
def _elevation_blk(W, n):
    """Smallest leg elevation ``-max(uz_i) / L`` (sine of the link angle) at the new state W_ND into W_EL; ANDs W_OK."""
    P = W_P
    sd = W_ND
    for j in range(n):
        rho, Lk, loff = W[(P + _RHO) * BLOCK + j], W[(P + _L) * BLOCK + j], W[(P + _LOFF) * BLOCK + j]
        d0, d1, d2 = W[(sd) * BLOCK + j], W[(sd + 1) * BLOCK + j], W[(sd + 2) * BLOCK + j]
        ok, el = elevation_s(rho, Lk, loff, d0, d1, d2)
        W[(W_EL) * BLOCK + j] = el
        W[(W_OK) * BLOCK + j] = W[(W_OK) * BLOCK + j] if ok else 0.0


@_jit
def _rk4_blk(W, n, dt, coulomb):
    """Classical RK4 of rows (W_ND, W_NV) in place, command W_QC held (m, m/s)."""
    h = 0.5 * dt
    c = dt / 6.0
    for k in range(3):
        for j in range(n):
            W[(W_SD + k) * BLOCK + j] = W[(W_ND + k) * BLOCK + j]
            W[(W_SV + k) * BLOCK + j] = W[(W_NV + k) * BLOCK + j]
    _accel_blk(W, n, coulomb)
    for k in range(3):
        for j in range(n):
            a = W[(W_KA + k) * BLOCK + j]
            W[(W_KS + k) * BLOCK + j] = a
            W[(W_SD + k) * BLOCK + j] = W[(W_ND + k) * BLOCK + j] + h * W[(W_NV + k) * BLOCK + j]
            W[(W_SV + k) * BLOCK + j] = W[(W_NV + k) * BLOCK + j] + h * a
    _accel_blk(W, n, coulomb)
    for k in range(3):
        for j in range(n):
            a = W[(W_KA + k) * BLOCK + j]
            W[(W_KS + 3 + k) * BLOCK + j] = W[(W_KS + k) * BLOCK + j] + a  # k1 + k2
            W[(W_KS + k) * BLOCK + j] += 2.0 * a  # k1 + 2 k2
            W[(W_SD + k) * BLOCK + j] = W[(W_ND + k) * BLOCK + j] + h * W[(W_SV + k) * BLOCK + j]
            W[(W_SV + k) * BLOCK + j] = W[(W_NV + k) * BLOCK + j] + h * a
    _accel_blk(W, n, coulomb)
    for k in range(3):
        for j in range(n):
            a = W[(W_KA + k) * BLOCK + j]
            W[(W_KS + 3 + k) * BLOCK + j] += a  # k1 + k2 + k3
            W[(W_KS + k) * BLOCK + j] += 2.0 * a  # k1 + 2 k2 + 2 k3
            W[(W_SD + k) * BLOCK + j] = W[(W_ND + k) * BLOCK + j] + dt * W[(W_SV + k) * BLOCK + j]
            W[(W_SV + k) * BLOCK + j] = W[(W_NV + k) * BLOCK + j] + dt * a
    _accel_blk(W, n, coulomb)
    for k in range(3):
        for j in range(n):
            v = W[(W_NV + k) * BLOCK + j]
            # d + dt/6 (v + 2 w + 2 x + y) with w = v + h k1, x = v + h k2, y = v + dt k3
            W[(W_ND + k) * BLOCK + j] += c * (6.0 * v + dt * W[(W_KS + 3 + k) * BLOCK + j])
            W[(W_NV + k) * BLOCK + j] = v + c * (W[(W_KS + k) * BLOCK + j] + W[(W_KA + k) * BLOCK + j])


@_jit
def _euler_blk(W, n, dt, coulomb):
    """Semi-implicit (symplectic) Euler of rows (W_ND, W_NV) in place: v += dt a(d, v); d += dt v."""
    for k in range(3):
        for j in range(n):
            W[(W_SD + k) * BLOCK + j] = W[(W_ND + k) * BLOCK + j]
            W[(W_SV + k) * BLOCK + j] = W[(W_NV + k) * BLOCK + j]
    _accel_blk(W, n, coulomb)
    for k in range(3):
        for j in range(n):
            v = W[(W_NV + k) * BLOCK + j] + dt * W[(W_KA + k) * BLOCK + j]
            W[(W_NV + k) * BLOCK + j] = v
            W[(W_ND + k) * BLOCK + j] += dt * v


# --------------------------------------------------------------------- controllers
@_inline
def _fz_cut(C, o, x):
    """Cut level (membership of x) of the input trapezoid at C[o:o + 6] (:func:`fuzzy_table`)."""
    a, d = C[o], C[o + 1]
    h = min(min((x - a) * C[o + 2] + C[o + 3], (d - x) * C[o + 4] + C[o + 5]), 1.0)
    return h if (x >= a and x <= d and h > 0.0) else 0.0


@_jit
def _fuzzy_sampled_blk(W, n, C):
    """The Mamdani baseline with the sampled centroid (``output_samples``, MATLAB's): W_B (N).

    Cut levels as in :func:`_fuzzy_blk`; then ``sum_i x_i mu_i / sum_i mu_i`` over the
    M kept output samples of :func:`fuzzy_sample_table`, ``mu_i = max_k min(h_k, mu_k(x_i))``;
    no sample firing gives 0.
    """
    lo, hi, g0 = C[C_FZLO], C[C_FZHI], C[C_FZGAIN]
    m = int(C[C_FZM])
    for jj in range(3):
        base = C_FZ + jj * 5 * _FZW
        sb = C_FZS + jj * m * _FZSW
        for j in range(n):
            x = min(max((W[(W_R + jj) * BLOCK + j] - W[(W_Y + jj) * BLOCK + j]) * _M_TO_CM, lo), hi)
            h0 = _fz_cut(C, base, x)
            h1 = _fz_cut(C, base + _FZW, x)
            h2 = _fz_cut(C, base + 2 * _FZW, x)
            h3 = _fz_cut(C, base + 3 * _FZW, x)
            h4 = _fz_cut(C, base + 4 * _FZW, x)
            num = 0.0
            den = 0.0
            for i in range(m):
                o = sb + i * _FZSW
                mu = max(max(max(max(min(h0, C[o + 1]), min(h1, C[o + 2])), min(h2, C[o + 3])),
                             min(h3, C[o + 4])), min(h4, C[o + 5]))
                num += C[o] * mu
                den += mu
            W[(W_B + jj) * BLOCK + j] = g0 * (num / den if den > 0.0 else 0.0)
    for j in range(n):
        W[(W_BOK) * BLOCK + j] = 1.0


@_jit
def _fuzzy_blk(W, n, C):
    """The Mamdani baseline (eqs of section 5) on the measured positions W_Y: W_B (N).

    Per joint, the error ``e = d_ref - d`` in cm is clipped to the universe and
    fuzzified by the five input trapezoids (``min(L, 1, R)``, branch-free with the
    coefficients of :func:`fuzzy_table`); the centroid of the clipped, disjoint
    output triangles is ``sum A x / sum A``; no rule firing gives 0. With the
    sampled centroid (``C[C_FZSAMPLED]``) :func:`_fuzzy_sampled_blk` runs instead.
    """
    if C[C_FZSAMPLED] != 0.0:
        _fuzzy_sampled_blk(W, n, C)
        return
    lo, hi, g0 = C[C_FZLO], C[C_FZHI], C[C_FZGAIN]
    sy = W_Y
    for jj in range(3):
        base = C_FZ + jj * 5 * _FZW
        for j in range(n):
            x = min(max((W[(W_R + jj) * BLOCK + j] - W[(sy + jj) * BLOCK + j]) * _M_TO_CM, lo), hi)
            num = 0.0
            den = 0.0
            for k in range(5):
                o = base + k * _FZW
                a, d = C[o], C[o + 1]
                h = min(min((x - a) * C[o + 2] + C[o + 3], (d - x) * C[o + 4] + C[o + 5]), 1.0)
                h = h if (x >= a and x <= d and h > 0.0) else 0.0
                hh = h * (2.0 - h)
                a0 = C[o + 6]
                num += a0 * (C[o + 7] * hh + C[o + 8] * h * (3.0 - 3.0 * h + h * h))
                den += a0 * hh
            W[(W_B + jj) * BLOCK + j] = g0 * (num / den if den > 0.0 else 0.0)
    for j in range(n):
        W[(W_BOK) * BLOCK + j] = 1.0


@_jit
def _baseline_blk(W, n, C, ctrl):
    """Baseline force (N) of the built-in controller on the measured state (W_Y, W_YV): W_B, W_BOK.

    PD: ``kp e + kd e_dot`` (+ the model's gravity force); computed torque: the
    model's inverse dynamics at ``a_ref + kp e + kd e_dot`` (+ its friction).
    """
    if ctrl == CTRL_FUZZY:
        _fuzzy_blk(W, n, C)
        return
    if ctrl == CTRL_NONE:
        for j in range(n):
            for k in range(3):
                W[(W_B + k) * BLOCK + j] = 0.0
            W[(W_BOK) * BLOCK + j] = 1.0
        return
    if ctrl == CTRL_PD:
        if C[C_COMP] != 0.0:  # gravity compensation: the model's force at rest
            for k in range(3):
                for j in range(n):
                    W[(W_IV + k) * BLOCK + j] = 0.0
                    W[(W_IA + k) * BLOCK + j] = 0.0
            _invdyn_blk(W, n)
        else:
            for j in range(n):
                for k in range(3):
                    W[(W_B + k) * BLOCK + j] = 0.0
                W[(W_BOK) * BLOCK + j] = 1.0
        for k in range(3):
            for j in range(n):
                W[(W_B + k) * BLOCK + j] += C[C_KP + k] * (W[(W_R + k) * BLOCK + j] - W[(W_Y + k) * BLOCK + j]) + C[C_KD + k] * (W[(W_RV + k) * BLOCK + j] - W[(W_YV + k) * BLOCK + j])
        return
    # computed torque
    for k in range(3):
        for j in range(n):
            W[(W_IV + k) * BLOCK + j] = W[(W_YV + k) * BLOCK + j]
            W[(W_IA + k) * BLOCK + j] = (W[(W_RA + k) * BLOCK + j] + C[C_KP + k] * (W[(W_R + k) * BLOCK + j] - W[(W_Y + k) * BLOCK + j])
                              + C[C_KD + k] * (W[(W_RV + k) * BLOCK + j] - W[(W_YV + k) * BLOCK + j]))
    _invdyn_blk(W, n)
    if C[C_COMP] != 0.0:
        for j in range(n):
            b = W[(W_MP + _B) * BLOCK + j]
            for k in range(3):
                W[(W_B + k) * BLOCK + j] += b * W[(W_YV + k) * BLOCK + j]
        for j in range(n):
            fc, veps = W[(W_MP + _FC) * BLOCK + j], W[(W_MP + _VEPS) * BLOCK + j]
            if fc > 0.0:
                for k in range(3):
                    W[(W_B + k) * BLOCK + j] += fc * math.tanh(W[(W_YV + k) * BLOCK + j] / veps)


# --------------------------------------------------------------------- reference
@_jit
def _segment(r, ko, nseg, t, k):
    """Index of the quintic segment containing t, searching on from segment k."""
    while k > 0 and t < r[ko + k]:
        k -= 1
    while k < nseg - 1 and t >= r[ko + k + 1]:
        k += 1
    return k


@_jit
def _reference_blk(W, n, lo_, Z, R, vo, ko):
    """Quintic reference (eq 48) of the live lanes at their time: W_R (m), W_RV (m/s), W_RA (m/s^2).

    Before the first knot and after the last the reference rests at the end
    point. Returns the number of live lanes.
    """
    alive = 0
    for j in range(n):
        if W[(W_ALIVE) * BLOCK + j] == 0.0:
            continue
        alive += 1
        i = Z[lo_ + j, Z_IDX]
        r = R[i]
        ns = Z[i, Z_NSEG]
        t = W[(W_T) * BLOCK + j]
        if t <= r[ko] or t >= r[ko + ns]:
            e = vo if t <= r[ko] else vo + 3 * ns
            for k in range(3):
                W[(W_R + k) * BLOCK + j] = r[e + k]
                W[(W_RV + k) * BLOCK + j] = 0.0
                W[(W_RA + k) * BLOCK + j] = 0.0
            continue
        seg = _segment(r, ko, ns, t, Z[i, Z_SEG])
        Z[i, Z_SEG] = seg
        T = r[ko + seg + 1] - r[ko + seg]
        s = (t - r[ko + seg]) / T
        s2 = s * s
        s3 = s2 * s
        bp = 10.0 * s3 - 15.0 * s3 * s + 6.0 * s3 * s2
        bv = (30.0 * s2 - 60.0 * s3 + 30.0 * s3 * s) / T
        ba = (60.0 * s - 180.0 * s2 + 120.0 * s3) / (T * T)
        q = vo + 3 * seg
        for k in range(3):
            dq = r[q + 3 + k] - r[q + k]
            W[(W_R + k) * BLOCK + j] = r[q + k] + dq * bp
            W[(W_RV + k) * BLOCK + j] = dq * bv
            W[(W_RA + k) * BLOCK + j] = dq * ba
    return alive


# --------------------------------------------------------------------- servo-loop perturbations
@_jit
def _measure_blk(W, n, lo_, X, Z, C, noise, kk):
    """What the controller measures (rows W_Y, W_YV): noise, low-pass filter, delay."""
    has_noise = noise.shape[1] > 0
    hm = int(C[C_HM])
    for j in range(n):
        if W[(W_ALIVE) * BLOCK + j] == 0.0:
            continue
        i = Z[lo_ + j, Z_IDX]
        x = X[i]
        # rows W_Y, W_YV are adjacent: y_k = W[W_Y + k] for k < 6 (positions, then velocities)
        for k in range(3):
            W[(W_Y + k) * BLOCK + j] = W[(W_D + k) * BLOCK + j]
            W[(W_Y + 3 + k) * BLOCK + j] = W[(W_V + k) * BLOCK + j]
        if has_noise:
            for k in range(3):
                W[(W_Y + k) * BLOCK + j] += x[X_SIGP] * noise[i, kk, k]
                W[(W_Y + 3 + k) * BLOCK + j] += x[X_SIGV] * noise[i, kk, 3 + k]
        alpha = x[X_FALPHA]
        if alpha > 0.0:
            for k in range(6):
                x[X_FILT + k] += alpha * (W[(W_Y + k) * BLOCK + j] - x[X_FILT + k])
                W[(W_Y + k) * BLOCK + j] = x[X_FILT + k]
        head = Z[i, Z_HEAD] + 1
        Z[i, Z_HEAD] = head
        md = Z[i, Z_MDELAY]
        if md > 0:
            o = NX + MEAS_W * (head % hm)
            for k in range(6):
                x[o + k] = W[(W_Y + k) * BLOCK + j]
            o = NX + MEAS_W * ((head - md) % hm)
            for k in range(6):
                W[(W_Y + k) * BLOCK + j] = x[o + k]


@_jit
def _actuate_blk(W, n, lo_, X, Z, C, noise, kk):
    """The command on its way to the actuator (rows W_QC, before saturation): delay, noise, lag."""
    has_noise = noise.shape[1] > 0
    hm, hc = int(C[C_HM]), int(C[C_HC])
    dt = C[C_DT]
    for j in range(n):
        if W[(W_ALIVE) * BLOCK + j] == 0.0:
            continue
        i = Z[lo_ + j, Z_IDX]
        x = X[i]
        ad = Z[i, Z_ADELAY]
        head = Z[i, Z_HEAD]
        if ad > 0:  # the command reaches the actuator ad plant steps later
            o = NX + MEAS_W * hm + CMD_W * (head % hc)
            for k in range(3):
                x[o + k] = W[(W_QC + k) * BLOCK + j]
            o = NX + MEAS_W * hm + CMD_W * ((head - ad) % hc)
            for k in range(3):
                W[(W_QC + k) * BLOCK + j] = x[o + k]
        if has_noise:
            for k in range(3):
                W[(W_QC + k) * BLOCK + j] += x[X_SIGA] * noise[i, kk, 6 + k]
        lag = x[X_LAG]
        if lag > 0.0:  # first-order actuator response, exact for a command held over the step
            c = 1.0 - math.exp(-dt / lag)
            for k in range(3):
                x[X_QACT + k] += c * (W[(W_QC + k) * BLOCK + j] - x[X_QACT + k])
                W[(W_QC + k) * BLOCK + j] = x[X_QACT + k]


# --------------------------------------------------------------------- one block
@_jit
def _gather(W, n, lo_, X, Z, R):
    coulomb = False
    for j in range(n):
        i = Z[lo_ + j, Z_IDX]
        x = X[i]
        r = R[i]
        for k in range(3):
            W[(W_D + k) * BLOCK + j] = x[X_D + k]
            W[(W_V + k) * BLOCK + j] = x[X_V + k]
            W[(W_U + k) * BLOCK + j] = x[X_RES + k]
            W[(W_F + k) * BLOCK + j] = x[X_PUSH + k]
            W[(W_Q + k) * BLOCK + j] = x[X_APPL + k]
            W[(W_E + k) * BLOCK + j] = 0.0
            W[(W_M + k) * BLOCK + j] = 0.0
            W[(W_SF + k) * BLOCK + j] = 0.0
            W[(W_FR + k) * BLOCK + j] = 0.0
        W[(W_T) * BLOCK + j] = x[X_T]
        W[(W_ALIVE) * BLOCK + j] = 1.0
        W[(W_ST) * BLOCK + j] = STATUS_OK
        for c in range(2 * N_PARAMS):
            W[(W_P + c) * BLOCK + j] = r[c]
        coulomb = coulomb or r[_FC] > 0.0
    return coulomb


@_jit
def _measure_exact(W, n):
    """The controller measures the state as it is: W_Y, W_YV = W_D, W_V."""
    for k in range(3):
        for j in range(n):
            W[(W_Y + k) * BLOCK + j] = W[(W_D + k) * BLOCK + j]
            W[(W_YV + k) * BLOCK + j] = W[(W_V + k) * BLOCK + j]


@_jit
def _plant_step(W, n, C, ctrl, perturbed):
    """Error sums at t_k, the baseline on the measured state, command = baseline + residual."""
    # the error at t_k counts for every live lane; unperturbed, the controller measures the state
    for j in range(n):
        mk = W[(W_ALIVE) * BLOCK + j]
        for k in range(3):
            e = W[(W_R + k) * BLOCK + j] - W[(W_D + k) * BLOCK + j]
            W[(W_E + k) * BLOCK + j] += mk * (e * e)
            W[(W_M + k) * BLOCK + j] = max(W[(W_M + k) * BLOCK + j], mk * abs(e))
    if not perturbed:
        _measure_exact(W, n)
    _baseline_blk(W, n, C, ctrl)
    for k in range(3):
        for j in range(n):
            W[(W_QC + k) * BLOCK + j] = W[(W_B + k) * BLOCK + j] + W[(W_U + k) * BLOCK + j]


@_jit
def _integrate_blk(W, n, C, coulomb):
    """Saturate W_QC, integrate ``n_int`` steps, check the new state, masked update (vectorised)."""
    dt = C[C_DT]
    min_elev = C[C_MINEL]
    n_int = int(C[C_NINT])
    h = dt / n_int
    for j in range(n):
        fmax = W[(W_P + _FMAX) * BLOCK + j]
        for k in range(3):
            W[(W_QC + k) * BLOCK + j] = min(max(W[(W_QC + k) * BLOCK + j], -fmax), fmax)
            W[(W_ND + k) * BLOCK + j] = W[(W_D + k) * BLOCK + j]
            W[(W_NV + k) * BLOCK + j] = W[(W_V + k) * BLOCK + j]
        W[(W_OK) * BLOCK + j] = 1.0
    if int(C[C_METHOD]) == METHOD_EULER:
        for _ in range(n_int):
            _euler_blk(W, n, h, coulomb)
    else:
        for _ in range(n_int):
            _rk4_blk(W, n, h, coulomb)
    _elevation_blk(W, n)
    for j in range(n):
        al = W[(W_ALIVE) * BLOCK + j] != 0.0
        nd0, nd1, nd2 = W[(W_ND) * BLOCK + j], W[(W_ND + 1) * BLOCK + j], W[(W_ND + 2) * BLOCK + j]
        fin = math.isfinite(nd0 + nd1 + nd2 + W[(W_NV) * BLOCK + j] + W[(W_NV + 1) * BLOCK + j] + W[(W_NV + 2) * BLOCK + j])
        iok = (W[(W_OK) * BLOCK + j] != 0.0) & fin
        bok = W[(W_BOK) * BLOCK + j] != 0.0
        lo, hi = W[(W_P + _DMIN) * BLOCK + j], W[(W_P + _DMAX) * BLOCK + j]
        inlim = (nd0 >= lo) & (nd1 >= lo) & (nd2 >= lo) & (nd0 <= hi) & (nd1 <= hi) & (nd2 <= hi)
        st = (STATUS_OK if W[(W_EL) * BLOCK + j] >= min_elev else STATUS_SINGULAR) if inlim else STATUS_JOINT_LIMIT
        st = st if (bok & iok) else STATUS_DIVERGED
        # the force counts once the baseline is valid, the new state once the integration is valid
        fq = al & bok
        up = fq & iok
        mf = 1.0 if fq else 0.0
        for k in range(3):
            q = W[(W_QC + k) * BLOCK + j]
            W[(W_SF + k) * BLOCK + j] += mf * (q * q)
            W[(W_Q + k) * BLOCK + j] = q if fq else W[(W_Q + k) * BLOCK + j]
            W[(W_D + k) * BLOCK + j] = W[(W_ND + k) * BLOCK + j] if up else W[(W_D + k) * BLOCK + j]
            W[(W_V + k) * BLOCK + j] = W[(W_NV + k) * BLOCK + j] if up else W[(W_V + k) * BLOCK + j]
        W[(W_T) * BLOCK + j] += dt if up else 0.0
        W[(W_ST) * BLOCK + j] = st if al else W[(W_ST) * BLOCK + j]
        W[(W_ALIVE) * BLOCK + j] = 1.0 if (al and st == STATUS_OK) else 0.0


@_jit
def _finish(W, n, lo_, X, Z, R, C, obs, vo, ko, ctrl):
    """Write back; baseline and error at the final state, reward, episode flags, observation."""
    n_sub = int(C[C_NSUB])
    for j in range(n):
        W[(W_ALIVE) * BLOCK + j] = 1.0  # the reference of every lane at its final time
    _reference_blk(W, n, lo_, Z, R, vo, ko)
    _measure_exact(W, n)
    _baseline_blk(W, n, C, ctrl)
    es, clip = C[C_ERR], C[C_CLIP]
    ps, vs, acs, fs = C[C_POS], C[C_VEL], C[C_ACC], C[C_FORCE]
    shape, ratec = int(C[C_SHAPE]), C[C_RATEC]
    prev_obs = obs.shape[1] > 22  # the observation carries the previous action (obs_previous_action)
    for j in range(n):
        i = Z[lo_ + j, Z_IDX]
        x = X[i]
        z = Z[i]
        o = obs[i]
        for k in range(3):
            d, v = W[(W_D + k) * BLOCK + j], W[(W_V + k) * BLOCK + j]
            r, rv, ra, bf = W[(W_R + k) * BLOCK + j], W[(W_RV + k) * BLOCK + j], W[(W_RA + k) * BLOCK + j], W[(W_B + k) * BLOCK + j]
            x[X_D + k] = d
            x[X_V + k] = v
            x[X_SQE + k] = W[(W_E + k) * BLOCK + j]
            x[X_MAXE + k] = W[(W_M + k) * BLOCK + j]
            x[X_SQF + k] = W[(W_SF + k) * BLOCK + j]
            x[X_APPL + k] = W[(W_Q + k) * BLOCK + j]
            x[X_BASE + k] = bf
            x[X_ERR + k] = r - d
            o[k] = min(max(d / ps, -clip), clip)
            o[3 + k] = min(max(v / vs, -clip), clip)
            o[6 + k] = min(max(r / ps, -clip), clip)
            o[9 + k] = min(max(rv / vs, -clip), clip)
            o[12 + k] = min(max(ra / acs, -clip), clip)
            o[15 + k] = min(max((r - d) / es, -clip), clip)
            o[18 + k] = min(max(bf / fs, -clip), clip)
        ti = W[(W_T) * BLOCK + j]
        x[X_T] = ti
        o[21] = min(max(ti / x[X_DUR], 0.0), 1.0)
        st = int(W[(W_ST) * BLOCK + j])
        z[Z_STATUS] = st
        nst = z[Z_STEPS] + 1
        z[Z_STEPS] = nst
        msq = (x[X_SQE] + x[X_SQE + 1] + x[X_SQE + 2]) / (3.0 * n_sub) / (es * es)
        if shape == 1:
            msq = math.log1p(msq)
        elif shape == 2:
            msq = math.sqrt(1.0 + msq) - 1.0
        cost = min(msq, C[C_MAXC])
        a0, a1, a2 = x[X_ACT], x[X_ACT + 1], x[X_ACT + 2]
        rew = -cost - C[C_ACTC] * (a0 * a0 + a1 * a1 + a2 * a2) / 3.0
        if ratec != 0.0:
            d0, d1, d2 = a0 - x[X_PREV], a1 - x[X_PREV + 1], a2 - x[X_PREV + 2]
            rew -= ratec * (d0 * d0 + d1 * d1 + d2 * d2) / 3.0
        if prev_obs:
            o[22], o[23], o[24] = a0, a1, a2
        te = st != STATUS_OK
        x[X_REW] = rew - C[C_PEN] if te else rew
        z[Z_TERM] = 1 if te else 0
        z[Z_TRUNC] = 1 if (nst >= z[Z_MAXSTEPS] and not te) else 0


@_jit
def _servo_block(b, m, W, X, Z, R, C, obs, noise, vo, ko):
    """``n_sub`` plant steps and the agent's side of the step for block b of the m stepping robots.

    ``W`` is the block's scratch (NW * BLOCK); the robots are ``Z[b * BLOCK:, Z_IDX]``.
    """
    lo_ = b * BLOCK
    n = min(BLOCK, m - lo_)
    coulomb = _gather(W, n, lo_, X, Z, R)
    ctrl = int(C[C_CTRL])
    perturbed = C[C_PERTURB] != 0.0
    for kk in range(int(C[C_NSUB])):
        if _reference_blk(W, n, lo_, Z, R, vo, ko) == 0:
            break
        if perturbed:
            _measure_blk(W, n, lo_, X, Z, C, noise, kk)
        _plant_step(W, n, C, ctrl, perturbed)
        if perturbed:
            _actuate_blk(W, n, lo_, X, Z, C, noise, kk)
        _integrate_blk(W, n, C, coulomb)
    _finish(W, n, lo_, X, Z, R, C, obs, vo, ko, ctrl)


# --------------------------------------------------------------------- entry points
@_jit
def _take_actions(X, C, act, stepping):
    """Validate (finite) and take the normalised actions; returns the first bad robot or -1."""
    n = X.shape[0]
    for i in range(n):
        if stepping[i] and not (math.isfinite(act[i, 0]) and math.isfinite(act[i, 1]) and math.isfinite(act[i, 2])):
            return i
    own = C[C_OWNRES] != 0.0
    sc = C[C_RSCALE]
    for i in range(n):
        if stepping[i]:
            for k in range(3):
                a = min(max(float(act[i, k]), -1.0), 1.0)
                X[i, X_PREV + k] = X[i, X_ACT + k]
                X[i, X_ACT + k] = a
                if own:
                    X[i, X_RES + k] = sc * a
    return -1


@_jit
def _layout(R):
    """Offsets of the via points and the knot times in ``R`` (:func:`r_layout` of the k_max its width holds)."""
    k_max = (R.shape[1] - _R_WIDTH_0) // _R_WIDTH_PER_POINT
    return R_VIA, _R_KNOTS_0 + _R_KNOTS_PER_POINT * k_max


@_jit
def _index_stepping(Z, stepping):
    """Write the stepping robots' indices into Z[:, Z_IDX]; return how many."""
    m = 0
    for i in range(stepping.shape[0]):
        if stepping[i]:
            Z[m, Z_IDX] = i
            m += 1
    return m


@_jit
def _servo_serial(X, Z, R, C, obs, act, stepping, noise, work):
    bad = _take_actions(X, C, act, stepping)
    if bad >= 0:
        return bad
    m = _index_stepping(Z, stepping)
    vo, ko = _layout(R)
    for b in range((m + BLOCK - 1) // BLOCK):
        _servo_block(b, m, work, X, Z, R, C, obs, noise, vo, ko)
    return -1


@nb.njit(cache=True, nogil=True, parallel=True, error_model="numpy")
def _servo_parallel(X, Z, R, C, obs, act, stepping, noise, work):
    bad = _take_actions(X, C, act, stepping)
    if bad >= 0:
        return bad
    m = _index_stepping(Z, stepping)
    vo, ko = _layout(R)
    for b in nb.prange((m + BLOCK - 1) // BLOCK):
        _servo_block(b, m, np.empty(NW * BLOCK), X, Z, R, C, obs, noise, vo, ko)
    return -1


def kernel_for(n: int):
    """The compiled :func:`servo_steps` for a batch of n robots (serial up to :data:`SERIAL_MAX`)."""
    return _servo_serial if n <= SERIAL_MAX else _servo_parallel


def servo_steps(X, Z, R, C, obs, act, stepping, noise, work=None) -> int:
    """Take the agents' actions and advance the stepping robots by one agent step, in place.

    Args:
        X: float64 (N, :func:`x_layout` width), columns ``X_*``: carriage positions
            ``d`` (m) and velocities (m/s), time (s), residual force (N; written
            from the action unless ``C[C_OWNRES] == 0``), external platform force
            (N), the action taken (clipped); written: tracking error at the final
            state (m), the baseline's force there (N), the last applied (saturated)
            force (N), sums over the plant steps of the squared tracking error
            (m^2), max |error| (m), sum of squared applied force (N^2), the reward;
            read: the trajectory duration (s, for the phase); then the servo-loop
            perturbation settings and states and the delay ring buffers.
        Z: int64 (N, NZ), columns ``Z_*`` (:data:`Z_LAYOUT`): status (written, ``STATUS_*``), agent
            steps taken (incremented), episode length, number of segments,
            terminated and truncated flags (written), delays (plant steps), ring
            head, current segment.
        R: float64 (N, :func:`r_layout` width): plant and controller-model
            parameters (:func:`pack_params`), via points (m) and knot times (s).
        C: float64 (NC,) (:data:`C_LAYOUT`), :func:`pack_constants`.
        obs: out (N, 22) float32 observation (layout in ``envs/core.py``).
        act: (N, 3) float32 or float64 normalised actions; robots not stepping are ignored.
        stepping: bool (N,), the robots to advance.
        noise: standard normal draws (N, n_sub, 9) for the measured position,
            velocity and the actuator force, scaled by ``X_SIG*``; shape (N, 0, 9)
            when the loop is noise-free.
        work: float64 scratch (NW * BLOCK,) for the serial build (allocated if None).

    Returns:
        -1, or the index of the first stepping robot whose action is not finite
        (then nothing was changed).

    The servo loop at each plant step: the controller measures the state (plus
    noise, through the optional first-order low-pass filter
    ``y += alpha (y_meas - y)``, ``Z_MDELAY`` steps late), its command plus the
    residual reaches the actuator ``Z_ADELAY`` steps late, plus actuator noise,
    through the optional first-order lag ``tau`` (``X_LAG``), saturated.
    """
    if work is None:
        work = np.empty(NW * BLOCK)
    return kernel_for(X.shape[0])(X, Z, R, C, obs, act, stepping, noise, work)


# --------------------------------------------------------------------- single-robot entry points (tests, benchmarks)
@_jit
def _one_robot_w(p, d, v, Q, F):
    W = np.zeros(NW * BLOCK)
    for c in range(N_PARAMS):
        W[(W_P + c) * BLOCK] = p[c]
        W[(W_MP + c) * BLOCK] = p[c]
    for k in range(3):
        W[(W_SD + k) * BLOCK] = W[(W_ND + k) * BLOCK] = W[(W_Y + k) * BLOCK] = d[k]
        W[(W_SV + k) * BLOCK] = W[(W_NV + k) * BLOCK] = W[(W_IV + k) * BLOCK] = v[k]
        W[(W_QC + k) * BLOCK] = Q[k]
        W[(W_F + k) * BLOCK] = F[k]
    W[W_OK * BLOCK] = 1.0
    return W


def _column(W: NDArray[np.float64], row: int) -> NDArray[np.float64]:
    return np.array([W[(row + k) * BLOCK] for k in range(3)])


def accel_row(p, d, v, Q, F):
    """Plant acceleration (m/s^2) of one robot from a packed parameter row (tests)."""
    W = _one_robot_w(p, np.asarray(d, float), np.asarray(v, float), np.asarray(Q, float), np.asarray(F, float))
    _accel_blk(W, 1, p[_FC] > 0.0)
    return W[W_OK * BLOCK] != 0.0, _column(W, W_KA)


def inverse_dynamics_row(p, d, v, a):
    """Rigid-body joint forces (N) of one robot from a packed parameter row (tests)."""
    z = np.zeros(3)
    W = _one_robot_w(p, np.asarray(d, float), np.asarray(v, float), z, z)
    for k in range(3):
        W[(W_IA + k) * BLOCK] = a[k]
    _invdyn_blk(W, 1)
    return W[W_BOK * BLOCK] != 0.0, _column(W, W_B)


@_jit
def fuzzy_errors(C, e_cm):
    """The kernel's fuzzy output (output units) for errors e (M, 3) in cm (tests)."""
    m = e_cm.shape[0]
    out = np.empty_like(e_cm)
    W = np.zeros(NW * BLOCK)
    g0 = C[C_FZGAIN]
    for lo_ in range(0, m, BLOCK):
        n = min(BLOCK, m - lo_)
        for j in range(n):
            for k in range(3):
                W[(W_R + k) * BLOCK + j] = e_cm[lo_ + j, k] / _M_TO_CM
                W[(W_Y + k) * BLOCK + j] = 0.0
        _fuzzy_blk(W, n, C)
        for j in range(n):
            for k in range(3):
                out[lo_ + j, k] = W[(W_B + k) * BLOCK + j] / g0
    return out
