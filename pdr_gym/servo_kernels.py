"""The compiled stages of the servo loop on a block of robots: baseline, reference, perturbations, one block.

Part of :mod:`pdr_gym.servo` (which re-exports every name defined here; its entry points run
:func:`_servo_block` over the blocks of a batch). Each stage is a branch-free loop over the lanes
of the block's scratch array ``W`` (rows :data:`pdr_gym.servo_layout.W_LAYOUT`): the built-in
baselines by law id (``CTRL_*``: :func:`_baseline_blk`, the fuzzy law :func:`_fuzzy_blk` and its
sampled centroid), the quintic reference (:func:`_reference_blk`), the servo-loop perturbations
(:func:`_measure_blk`, :func:`_actuate_blk`), and one block's agent step: gather, ``n_sub`` plant
steps (:func:`_plant_step`, :func:`_integrate_blk` with the plant of :mod:`pdr_gym.servo_plant`),
write-back with reward, flags and observation (:func:`_finish`); :func:`_servo_one_robot`, the block of a single
robot.

Vectorisation rules the loops keep (checked in the generated code: LLVM leaves a lane loop scalar otherwise):
a lane loop ``for j in range(n)`` reads and writes rows at compile-time offsets and has no loop inside that
stores (per-joint work is ``for k in range(3): for j in range(n):``, joints outside), and reads no per-robot
array through ``Z_IDX`` (the reference keeps its segment in rows, :func:`_reference_blk`). A lane loop stores no
select of its destination's own value (``W[row] = x if c else W[row]``, ``max(W[row], x)``, or a select of constants
chosen by flags): LLVM makes those masked stores (``vmaskmovpd``), which cost AMD's cores more than a plain store, so
the kernels select into rows free at that point (the integrator's stage rows ``W_SD``, ``W_SV``, ``W_KA``, ``W_KS``
between integrations) and copy them back, or compute flags as ``np.float64`` of a bool (the status); the values are
the same to the bit (``benchmarks/bench_ab.py --identical``), and ``tests/test_servo.py`` checks the stages' code
holds no masked store.
"""

from __future__ import annotations

import math

import numpy as np

from pdr_gym.servo_layout import (
    _B, _DMAX, _DMIN, _FC, _FMAX, _FZSW, _FZW, _M_TO_CM, _VEPS, BLOCK, CMD_W, CTRL_FUZZY, CTRL_NONE, CTRL_PD, C_ACC,
    C_ACTC, C_CLIP, C_COMP, C_CTRL, C_RDELAY, C_DT, C_ERR, C_FORCE, C_FZ, C_FZGAIN, C_FZHI, C_FZRB, C_FZLO, C_FZM, C_FZS, C_FZSAMPLED,
    C_HC, C_HM, C_KD, C_KP, C_MAXC, C_METHOD, C_MINEL, C_NINT, C_NSUB, C_PEN, C_PERTURB, C_POS, C_PREVOBS, C_RATEC, C_SHAPE,
    C_VEL, INFO_W, MEAS_W, METHOD_CONST_ACCEL, METHOD_EULER, NX, N_PARAMS, STATUS_DIVERGED, STATUS_JOINT_LIMIT, STATUS_OK, STATUS_SINGULAR,
    W_ALIVE, W_B, W_BOK, W_D, W_E, W_EL, W_F, W_FR, W_G, W_IA, W_IV, W_KA, W_KS, W_M, W_MF, W_MP, W_MU, W_ND, W_NV, W_OK, W_P, W_Q, W_QC, W_R,
    W_RA, W_RH, W_RHV, W_RV, W_SD, W_SEG, W_SG0, W_SG1, W_SGB, W_SGD, W_SGQ, W_SGT, W_SF, W_ST, W_SV, W_T, W_U, W_V, W_Y, W_YV, X_ACT, X_APPL, X_BASE, X_D, X_DUR, X_ERR, X_FALPHA, X_FILT,
    X_GAIN, X_LAG, X_MAXE, X_PREV, X_PUSH, X_QACT, X_RES, X_REW, X_SIGA, X_SIGP, X_SIGV, X_SQE, X_SQF, X_T, X_V, Z_ADELAY,
    Z_HEAD, Z_IDX, Z_MAXSTEPS, Z_MDELAY, Z_NSEG, Z_SEG, Z_STATUS, Z_STEPS, Z_TERM, Z_TRUNC,
)
from pdr_gym.servo_plant import _const_accel_blk, _elevation_blk, _euler_blk, _inline, _invdyn_blk, _jit, _rk4_blk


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
    sampled centroid (``C[C_FZSAMPLED]``) :func:`_fuzzy_sampled_blk` runs instead. Where the table's sets
    are bound by their ramps (``C[C_FZRB]``, :func:`pdr_gym.servo_layout.fuzzy_ramps_bound`: the paper's), a
    membership is tested for ``h > 0`` alone, not also against its set's range: the same results to the bit,
    about a tenth less time (15.8 against 14.6 ns a robot in a stand-alone copy, 32 lanes).
    """
    if C[C_FZSAMPLED] != 0.0:
        _fuzzy_sampled_blk(W, n, C)
        return
    ramps_bound = C[C_FZRB] != 0.0
    for jj in range(3):
        if ramps_bound:  # two loops, not a branch in one: the test is a constant of each
            _fuzzy_joint(W, n, C, jj, False)
        else:
            _fuzzy_joint(W, n, C, jj, True)
    for j in range(n):
        W[(W_BOK) * BLOCK + j] = 1.0


@_inline
def _fuzzy_joint(W, n, C, jj, ranged):
    """:func:`_fuzzy_blk`'s force on joint ``jj`` (W_B), the memberships tested against their sets' ranges
    (``ranged``) or not (the table's sets are bound by their ramps: :func:`pdr_gym.servo_layout.fuzzy_ramps_bound`;
    the same memberships to the bit)."""
    lo, hi, g0 = C[C_FZLO], C[C_FZHI], C[C_FZGAIN]
    base = C_FZ + jj * 5 * _FZW
    for j in range(n):
        x = min(max((W[(W_R + jj) * BLOCK + j] - W[(W_Y + jj) * BLOCK + j]) * _M_TO_CM, lo), hi)
        num = 0.0
        den = 0.0
        for k in range(5):
            o = base + k * _FZW
            a, d = C[o], C[o + 1]
            h = min(min((x - a) * C[o + 2] + C[o + 3], (d - x) * C[o + 4] + C[o + 5]), 1.0)
            if ranged:
                h = h if (x >= a and x <= d and h > 0.0) else 0.0
            else:
                h = h if h > 0.0 else 0.0
            hh = h * (2.0 - h)
            a0 = C[o + 6]
            num += a0 * (C[o + 7] * hh + C[o + 8] * h * (3.0 - 3.0 * h + h * h))
            den += a0 * hh
        W[(W_B + jj) * BLOCK + j] = g0 * (num / den if den > 0.0 else 0.0)


@_inline
def _no_force(W, n):
    """A zero baseline force, valid: W_B = 0, W_BOK = 1."""
    for k in range(3):
        for j in range(n):
            W[(W_B + k) * BLOCK + j] = 0.0
    for j in range(n):
        W[(W_BOK) * BLOCK + j] = 1.0


@_jit
def _baseline_blk(W, n, C, ctrl):
    """Baseline force (N) of the built-in controller on the measured state (W_Y, W_YV): W_B, W_BOK.

    PD: ``kp e + kd e_dot`` (+ the model's gravity force); computed torque: the
    model's inverse dynamics at ``a_ref + kp e + kd e_dot`` (+ its friction). Each lane's
    gains are ``kp s^2``, ``kd s`` with ``s`` = W_G, the bandwidth scale of action_mode
    "bandwidth" (1 otherwise: the same products, bit for bit). With the law's ``reference_delay``
    ``h`` (C_RDELAY: seconds, or -1 for each lane's measurement age) the feedback error is
    ``e = d_ref(t - h) - d`` (and its rate; rows W_RH, W_RHV), the feedforward ``a_ref(t)`` stays: a
    measurement delayed by ``h`` is compared with the reference as delayed.
    """
    if ctrl == CTRL_FUZZY:
        _fuzzy_blk(W, n, C)
        return
    if ctrl == CTRL_NONE:
        _no_force(W, n)
        return
    # the feedback's reference: now (W_R, W_RV), or reference_delay ago (W_RH, W_RHV, by _delayed_reference_blk)
    wr, wrv = (W_RH, W_RHV) if C[C_RDELAY] != 0.0 else (W_R, W_RV)
    if ctrl == CTRL_PD:
        if C[C_COMP] != 0.0:  # gravity compensation: the model's force at rest
            for k in range(3):
                for j in range(n):
                    W[(W_IV + k) * BLOCK + j] = 0.0
                    W[(W_IA + k) * BLOCK + j] = 0.0
            _invdyn_blk(W, n)
        else:
            _no_force(W, n)
        for k in range(3):
            for j in range(n):
                g = W[(W_G + k) * BLOCK + j]
                W[(W_B + k) * BLOCK + j] += (C[C_KP + k] * g * g) * (W[(wr + k) * BLOCK + j] - W[(W_Y + k) * BLOCK + j]) + (C[C_KD + k] * g) * (W[(wrv + k) * BLOCK + j] - W[(W_YV + k) * BLOCK + j])
        return
    # computed torque
    for k in range(3):
        for j in range(n):
            g = W[(W_G + k) * BLOCK + j]
            W[(W_IV + k) * BLOCK + j] = W[(W_YV + k) * BLOCK + j]
            W[(W_IA + k) * BLOCK + j] = (W[(W_RA + k) * BLOCK + j] + (C[C_KP + k] * g * g) * (W[(wr + k) * BLOCK + j] - W[(W_Y + k) * BLOCK + j])
                              + (C[C_KD + k] * g) * (W[(wrv + k) * BLOCK + j] - W[(W_YV + k) * BLOCK + j]))
    _invdyn_blk(W, n)
    if C[C_COMP] != 0.0:
        for k in range(3):
            for j in range(n):
                W[(W_B + k) * BLOCK + j] += W[(W_MP + _B) * BLOCK + j] * W[(W_YV + k) * BLOCK + j]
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


#: Lanes below which :func:`_reference_blk` goes lane by lane (the vector loops' width: 8 doubles in AVX-512).
_VECTOR_LANES = 8


@_inline
def _quintic_basis(s, T):
    """The quintic's basis (eq 48) at ``s = (t - t_0) / T`` of a segment of ``T`` s: position (1), velocity (1/s),
    acceleration (1/s^2); a segment's reference is ``q_0 + (q_1 - q_0)`` times each."""
    s2 = s * s
    s3 = s2 * s
    bp = 10.0 * s3 - 15.0 * s3 * s + 6.0 * s3 * s2
    bv = (30.0 * s2 - 60.0 * s3 + 30.0 * s3 * s) / T
    ba = (60.0 * s - 180.0 * s2 + 120.0 * s3) / (T * T)
    return bp, bv, ba


@_inline
def _inside_segment(W, j):
    """Whether lane j's time is strictly inside the segment of its rows W_SG0 .. W_SGD."""
    t = W[(W_T) * BLOCK + j]
    return (t > W[(W_SG0) * BLOCK + j]) & (t < W[(W_SG1) * BLOCK + j])


@_jit
def _reference_lane(W, j, i, Z, R, vo, ko):
    """Lane j's reference at its time, from its trajectory (robot i: knots, via points; the segment searched from
    the lane's W_SEG, which :func:`_gather` takes from Z_SEG and :func:`_finish` writes back), and its segment rows
    W_SG0 .. W_SGD (:func:`_reference_blk`). Before the first knot and after the last
    the reference rests at the end point (and the segment rows are empty: ``t_0 = t_1``)."""
    r = R[i]
    ns = Z[i, Z_NSEG]
    t = W[(W_T) * BLOCK + j]
    if t <= r[ko] or t >= r[ko + ns]:
        e = vo if t <= r[ko] else vo + 3 * ns
        W[(W_SG0) * BLOCK + j] = W[(W_SG1) * BLOCK + j] = t
        for k in range(3):
            W[(W_R + k) * BLOCK + j] = r[e + k]
            W[(W_RV + k) * BLOCK + j] = 0.0
            W[(W_RA + k) * BLOCK + j] = 0.0
        return
    seg = _segment(r, ko, ns, t, int(W[(W_SEG) * BLOCK + j]))
    W[(W_SEG) * BLOCK + j] = seg
    _segment_rows(W, j, r, vo, ko, seg)
    _segment_reference(W, j)


@_inline
def _segment_reference(W, j):
    """Lane j's reference on the segment of its rows W_SG0 .. W_SGD, at its time (one lane: no basis rows)."""
    T = W[(W_SGT) * BLOCK + j]
    bp, bv, ba = _quintic_basis((W[(W_T) * BLOCK + j] - W[(W_SG0) * BLOCK + j]) / T, T)
    for k in range(3):
        dq = W[(W_SGD + k) * BLOCK + j]
        W[(W_R + k) * BLOCK + j] = W[(W_SGQ + k) * BLOCK + j] + dq * bp
        W[(W_RV + k) * BLOCK + j] = dq * bv
        W[(W_RA + k) * BLOCK + j] = dq * ba


@_inline
def _segment_rows(W, j, r, vo, ko, seg):
    """Lane j's segment rows for segment ``seg`` of the trajectory row r: its knots, length, start point, increment."""
    W[(W_SG0) * BLOCK + j] = r[ko + seg]
    W[(W_SG1) * BLOCK + j] = r[ko + seg + 1]
    W[(W_SGT) * BLOCK + j] = r[ko + seg + 1] - r[ko + seg]
    q = vo + 3 * seg
    for k in range(3):
        W[(W_SGQ + k) * BLOCK + j] = r[q + k]
        W[(W_SGD + k) * BLOCK + j] = r[q + 3 + k] - r[q + k]


@_jit
def _reference_blk(W, n, lo_, Z, R, vo, ko):
    """Quintic reference (eq 48) of the live lanes at their time: W_R (m), W_RV (m/s), W_RA (m/s^2).

    A lane inside the segment of its rows W_SG0 .. W_SGD (set by :func:`_gather` from Z_SEG) is evaluated
    there, in one branch-free loop over the block that reads no trajectory (it vectorises); the others (a
    new segment, before the first knot, after the last: where it rests at the end point) by
    :func:`_reference_lane`, which also moves their segment rows. Dead lanes keep their rows.
    Returns the number of live lanes.
    """
    alive = 0
    if n < _VECTOR_LANES:  # a few lanes (a single env): lane by lane, no vector loop to enter
        for j in range(n):
            if W[(W_ALIVE) * BLOCK + j] == 0.0:
                continue
            alive += 1
            if _inside_segment(W, j):
                _segment_reference(W, j)
            else:
                _reference_lane(W, j, Z[lo_ + j, Z_IDX], Z, R, vo, ko)
        return alive
    outside = 0
    for j in range(n):  # the basis of every lane (rows W_SGB), two loops: a loop over the joints inside does not vectorise
        al = W[(W_ALIVE) * BLOCK + j] != 0.0
        inside = _inside_segment(W, j)
        T = W[(W_SGT) * BLOCK + j]
        bp, bv, ba = _quintic_basis((W[(W_T) * BLOCK + j] - W[(W_SG0) * BLOCK + j]) / T, T)
        W[(W_SGB) * BLOCK + j] = bp
        W[(W_SGB + 1) * BLOCK + j] = bv
        W[(W_SGB + 2) * BLOCK + j] = ba
        alive += 1 if al else 0
        outside += 1 if (al and not inside) else 0
    # each lane's new reference, or its old one if dead, selected into the integrator's stage rows (free between
    # integrations) and copied back: a select stored over its own row becomes a masked store (module docstring)
    for k in range(3):
        for j in range(n):
            al = W[(W_ALIVE) * BLOCK + j] != 0.0
            dq = W[(W_SGD + k) * BLOCK + j]
            r, rv, ra = W[(W_R + k) * BLOCK + j], W[(W_RV + k) * BLOCK + j], W[(W_RA + k) * BLOCK + j]
            nr = W[(W_SGQ + k) * BLOCK + j] + dq * W[(W_SGB) * BLOCK + j]
            nrv = dq * W[(W_SGB + 1) * BLOCK + j]
            nra = dq * W[(W_SGB + 2) * BLOCK + j]
            W[(W_SD + k) * BLOCK + j] = nr if al else r
            W[(W_SV + k) * BLOCK + j] = nrv if al else rv
            W[(W_KA + k) * BLOCK + j] = nra if al else ra
    for k in range(3):
        for j in range(n):
            W[(W_R + k) * BLOCK + j] = W[(W_SD + k) * BLOCK + j]
            W[(W_RV + k) * BLOCK + j] = W[(W_SV + k) * BLOCK + j]
            W[(W_RA + k) * BLOCK + j] = W[(W_KA + k) * BLOCK + j]
    if outside:
        for j in range(n):
            if W[(W_ALIVE) * BLOCK + j] != 0.0 and not _inside_segment(W, j):
                _reference_lane(W, j, Z[lo_ + j, Z_IDX], Z, R, vo, ko)
    return alive


@_jit
def _delayed_reference_blk(W, n, lo_, Z, R, vo, ko, h, dt):
    """The quintic reference of the live lanes ``h`` seconds before their time: W_RH (m), W_RHV (m/s).

    The PD / computed-torque feedback's reference under ``reference_delay = h`` (:func:`_baseline_blk`); ``h < 0``
    (``"measured"``): each lane's measurement age, its measurement delay (Z_MDELAY plant steps of ``dt``). Before
    the first knot it rests at the start point (the robot rests there before the episode), as
    :func:`_reference_blk` does; the segment is searched from the current one without moving it.
    """
    for j in range(n):
        if W[(W_ALIVE) * BLOCK + j] == 0.0:
            continue
        i = Z[lo_ + j, Z_IDX]
        r = R[i]
        ns = Z[i, Z_NSEG]
        t = W[(W_T) * BLOCK + j] - (h if h > 0.0 else Z[i, Z_MDELAY] * dt)
        if t <= r[ko] or t >= r[ko + ns]:
            e = vo if t <= r[ko] else vo + 3 * ns
            for k in range(3):
                W[(W_RH + k) * BLOCK + j] = r[e + k]
                W[(W_RHV + k) * BLOCK + j] = 0.0
            continue
        seg = _segment(r, ko, ns, t, int(W[(W_SEG) * BLOCK + j]))
        T = r[ko + seg + 1] - r[ko + seg]
        bp, bv, _ba = _quintic_basis((t - r[ko + seg]) / T, T)
        q = vo + 3 * seg
        for k in range(3):
            dq = r[q + 3 + k] - r[q + k]
            W[(W_RH + k) * BLOCK + j] = r[q + k] + dq * bp
            W[(W_RHV + k) * BLOCK + j] = dq * bv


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
def _gather(W, n, lo_, X, Z, R, vo, ko, model):
    """The block's lanes from the batch: state, residual, force, parameters, the current segment's rows; whether any
    robot has Coulomb friction.

    ``model``: whether the baseline reads its model's parameters (rows W_MP: the computed-torque law, PD with gravity
    compensation; :func:`_reads_model`); the fuzzy law and PD without it do not, and their rows are left as they were.
    The rows every lane starts from a constant are filled row by row (vector stores), apart from the per-robot
    copies, which are a transposition (one robot's row of X and R to a column of W)."""
    for k in range(3):
        for j in range(n):
            W[(W_E + k) * BLOCK + j] = 0.0
            W[(W_M + k) * BLOCK + j] = 0.0
            W[(W_SF + k) * BLOCK + j] = 0.0
            W[(W_FR + k) * BLOCK + j] = 0.0
    for j in range(n):
        W[(W_ALIVE) * BLOCK + j] = 1.0
        W[(W_ST) * BLOCK + j] = STATUS_OK
    n_par = 2 * N_PARAMS if model else N_PARAMS  # W_MP follows W_P, as the controller model's parameters follow R's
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
            W[(W_G + k) * BLOCK + j] = x[X_GAIN + k]
        W[(W_T) * BLOCK + j] = x[X_T]
        for c in range(n_par):
            W[(W_P + c) * BLOCK + j] = r[c]
        seg = Z[i, Z_SEG]
        W[(W_SEG) * BLOCK + j] = seg
        _segment_rows(W, j, r, vo, ko, seg)
        coulomb = coulomb or r[_FC] > 0.0
    return coulomb


@_inline
def _reads_model(C):
    """Whether the baseline of ``C`` reads its model's parameters (W_MP; :func:`_baseline_blk`): every law but the fuzzy
    one, none, and PD without the model's gravity compensation (the computed-torque law, PD with it)."""
    ctrl = int(C[C_CTRL])
    return not (ctrl == CTRL_FUZZY or ctrl == CTRL_NONE or (ctrl == CTRL_PD and C[C_COMP] == 0.0))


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
    for k in range(3):  # joints outside, lanes inside: the lane loops vectorise (not with a joint loop inside)
        for j in range(n):
            mk = W[(W_ALIVE) * BLOCK + j]
            e = W[(W_R + k) * BLOCK + j] - W[(W_D + k) * BLOCK + j]
            W[(W_E + k) * BLOCK + j] += mk * (e * e)
            W[(W_KS + k) * BLOCK + j] = max(W[(W_M + k) * BLOCK + j], mk * abs(e))  # copied back below
    for k in range(3):
        for j in range(n):
            W[(W_M + k) * BLOCK + j] = W[(W_KS + k) * BLOCK + j]
    if not perturbed:
        _measure_exact(W, n)
    _baseline_blk(W, n, C, ctrl)
    for k in range(3):
        for j in range(n):
            W[(W_QC + k) * BLOCK + j] = W[(W_B + k) * BLOCK + j] + W[(W_U + k) * BLOCK + j]


@_jit
def _integrate_blk(W, n, C, coulomb, posed):
    """Saturate W_QC, integrate ``n_int`` steps, check the new state, masked update (vectorised).

    ``posed``: the state is the one the last pose check passed, its forward kinematics kept (every plant step of an
    agent step but the first): the first integrator step's first acceleration takes it (:func:`_accel_blk`)."""
    dt = C[C_DT]
    min_elev = C[C_MINEL]
    n_int = int(C[C_NINT])
    h = dt / n_int
    for k in range(3):
        for j in range(n):
            fmax = W[(W_P + _FMAX) * BLOCK + j]
            W[(W_QC + k) * BLOCK + j] = min(max(W[(W_QC + k) * BLOCK + j], -fmax), fmax)
            W[(W_ND + k) * BLOCK + j] = W[(W_D + k) * BLOCK + j]
            W[(W_NV + k) * BLOCK + j] = W[(W_V + k) * BLOCK + j]
    for j in range(n):
        W[(W_OK) * BLOCK + j] = 1.0
    method = int(C[C_METHOD])
    if method == METHOD_EULER:
        for i in range(n_int):
            _euler_blk(W, n, h, coulomb, posed and i == 0)
    elif method == METHOD_CONST_ACCEL:
        for i in range(n_int):
            _const_accel_blk(W, n, h, coulomb, posed and i == 0)
    else:
        for i in range(n_int):
            _rk4_blk(W, n, h, coulomb, posed and i == 0)
    _elevation_blk(W, n)
    # the status as arithmetic on 1.0 / 0.0 flags (``np.float64`` of a bool), exact for these small integers: as
    # selects, LLVM splits the stores into masked ones (module docstring)
    for j in range(n):
        alf = np.float64(W[(W_ALIVE) * BLOCK + j] != 0.0)
        nd0, nd1, nd2 = W[(W_ND) * BLOCK + j], W[(W_ND + 1) * BLOCK + j], W[(W_ND + 2) * BLOCK + j]
        fin = math.isfinite(nd0 + nd1 + nd2 + W[(W_NV) * BLOCK + j] + W[(W_NV + 1) * BLOCK + j] + W[(W_NV + 2) * BLOCK + j])
        iok = (W[(W_OK) * BLOCK + j] != 0.0) & fin
        bok = W[(W_BOK) * BLOCK + j] != 0.0
        lo, hi = W[(W_P + _DMIN) * BLOCK + j], W[(W_P + _DMAX) * BLOCK + j]
        inlim = (nd0 >= lo) & (nd1 >= lo) & (nd2 >= lo) & (nd0 <= hi) & (nd1 <= hi) & (nd2 <= hi)
        # OK, or SINGULAR below the elevation (NaN too); JOINT_LIMIT outside the travel; DIVERGED without a valid
        # baseline or integration
        st = STATUS_OK + np.float64(not (W[(W_EL) * BLOCK + j] >= min_elev)) * (STATUS_SINGULAR - STATUS_OK)
        st = STATUS_JOINT_LIMIT + np.float64(inlim) * (st - STATUS_JOINT_LIMIT)
        st = STATUS_DIVERGED + np.float64(bok & iok) * (st - STATUS_DIVERGED)
        # the force counts once the baseline is valid, the new state once the integration is valid (masks W_MF, W_MU)
        mf = alf * np.float64(bok)
        mu = mf * np.float64(iok)
        W[(W_MF) * BLOCK + j] = mf
        W[(W_MU) * BLOCK + j] = mu
        W[(W_T) * BLOCK + j] += dt * mu
        st0 = W[(W_ST) * BLOCK + j]
        W[(W_KS) * BLOCK + j] = st0 + alf * (st - st0)  # a live lane's new status, a dead one's old; copied back below
        W[(W_ALIVE) * BLOCK + j] = alf * np.float64(st == STATUS_OK)
    # the masked update selected into the integrator's stage rows (free now) and copied back: a select stored over
    # its own row becomes a masked store (module docstring)
    for k in range(3):
        for j in range(n):
            mf = W[(W_MF) * BLOCK + j]
            fq = mf != 0.0
            up = W[(W_MU) * BLOCK + j] != 0.0
            q, q0 = W[(W_QC + k) * BLOCK + j], W[(W_Q + k) * BLOCK + j]
            nd, d = W[(W_ND + k) * BLOCK + j], W[(W_D + k) * BLOCK + j]
            nv, v = W[(W_NV + k) * BLOCK + j], W[(W_V + k) * BLOCK + j]
            W[(W_SF + k) * BLOCK + j] += mf * (q * q)
            W[(W_KA + k) * BLOCK + j] = q if fq else q0
            W[(W_SD + k) * BLOCK + j] = nd if up else d
            W[(W_SV + k) * BLOCK + j] = nv if up else v
    for j in range(n):
        W[(W_ST) * BLOCK + j] = W[(W_KS) * BLOCK + j]
    for k in range(3):
        for j in range(n):
            W[(W_Q + k) * BLOCK + j] = W[(W_KA + k) * BLOCK + j]
            W[(W_D + k) * BLOCK + j] = W[(W_SD + k) * BLOCK + j]
            W[(W_V + k) * BLOCK + j] = W[(W_SV + k) * BLOCK + j]


@_jit
def _finish(W, n, lo_, X, Z, R, C, obs, vo, ko, ctrl, info):
    """Write back; baseline and error at the final state, reward, episode flags, observation; and each robot's info
    block (X's columns from X_ERR, :data:`INFO_W` of them) into its row of ``info`` unless ``info`` has no rows."""
    n_sub = int(C[C_NSUB])
    write_info = info.shape[0] != 0
    for j in range(n):
        W[(W_ALIVE) * BLOCK + j] = 1.0  # the reference of every lane at its final time
    _reference_blk(W, n, lo_, Z, R, vo, ko)
    if C[C_RDELAY] != 0.0:
        _delayed_reference_blk(W, n, lo_, Z, R, vo, ko, C[C_RDELAY], C[C_DT])
    _measure_exact(W, n)
    _baseline_blk(W, n, C, ctrl)
    es, clip = C[C_ERR], C[C_CLIP]
    ps, vs, acs, fs = C[C_POS], C[C_VEL], C[C_ACC], C[C_FORCE]
    shape, ratec = int(C[C_SHAPE]), C[C_RATEC]
    prev_obs = C[C_PREVOBS] != 0.0  # the observation carries the previous action (obs_previous_action)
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
        if write_info:  # the step's info block: the entries just written (and the residual the actions set)
            row = info[i]
            for c in range(INFO_W):
                row[c] = x[X_ERR + c]
        ti = W[(W_T) * BLOCK + j]
        x[X_T] = ti
        o[21] = min(max(ti / x[X_DUR], 0.0), 1.0)
        z[Z_SEG] = int(W[(W_SEG) * BLOCK + j])  # the segment the last reference was searched in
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


@_inline
def _block_plant_steps(W, n, lo_, X, Z, R, C, noise, vo, ko):
    """The block's ``n_sub`` plant steps for the ``n`` robots ``Z[lo_:lo_ + n, Z_IDX]`` in the block scratch ``W``, up
    to the write-back (:func:`_finish`); returns the baseline's law (``C_CTRL``). What it writes of the batch before
    the write-back: nothing unperturbed (the segment search's hint is kept in W_SEG until :func:`_finish`); in a
    perturbed task the measurement and command delay lines (``Z_HEAD``, the ring buffers in X)."""
    coulomb = _gather(W, n, lo_, X, Z, R, vo, ko, _reads_model(C))
    ctrl = int(C[C_CTRL])
    perturbed = C[C_PERTURB] != 0.0
    for kk in range(int(C[C_NSUB])):
        if _reference_blk(W, n, lo_, Z, R, vo, ko) == 0:
            break
        if C[C_RDELAY] != 0.0:
            _delayed_reference_blk(W, n, lo_, Z, R, vo, ko, C[C_RDELAY], C[C_DT])
        if perturbed:
            _measure_blk(W, n, lo_, X, Z, C, noise, kk)
        _plant_step(W, n, C, ctrl, perturbed)
        if perturbed:
            _actuate_blk(W, n, lo_, X, Z, C, noise, kk)
        _integrate_blk(W, n, C, coulomb, kk > 0)
    return ctrl


@_inline
def _block_agent_step(W, n, lo_, X, Z, R, C, obs, noise, vo, ko, info):
    """``n_sub`` plant steps (:func:`_block_plant_steps`) and the agent's side of the step (:func:`_finish`) for the
    ``n`` robots ``Z[lo_:lo_ + n, Z_IDX]`` in the block scratch ``W`` (inlined into :func:`_servo_block` and
    :func:`_servo_one_robot`)."""
    ctrl = _block_plant_steps(W, n, lo_, X, Z, R, C, noise, vo, ko)
    _finish(W, n, lo_, X, Z, R, C, obs, vo, ko, ctrl, info)


@_jit
def _servo_block(b, m, W, X, Z, R, C, obs, noise, vo, ko, info):
    """``n_sub`` plant steps and the agent's side of the step for block b of the m stepping robots.

    ``W`` is the block's scratch (NW * BLOCK); the robots are ``Z[b * BLOCK:, Z_IDX]``.
    """
    lo_ = b * BLOCK
    _block_agent_step(W, min(BLOCK, m - lo_), lo_, X, Z, R, C, obs, noise, vo, ko, info)


@_jit
def _servo_one_robot(W, X, Z, R, C, obs, noise, vo, ko, info):
    """:func:`_servo_block` of one stepping robot (``Z[0, Z_IDX]``): the same stages, with the block's lane count
    a constant the compiler sees. The literal 1 (and 0, the first lane) reach the stages as literal argument types,
    so numba compiles each stage once more for them and LLVM drops the lane loops' vector and remainder paths: a
    single env's kernel ran 6.2 against 6.7 us a step (``python benchmarks/bench_single.py --n 1``'s part 2, the
    2-core AMD EPYC, shipped x86-64-v3 kernels, when this was written), for about 15 s more of a first compile
    where no shipped kernel runs (``gym.make`` and a step with an empty cache: 43-44 against 26-29 s).

    The same operations on the one lane as :func:`_servo_block` runs there, so the same results to the bit
    (``tests/test_servo.py::test_the_one_robot_block_is_the_generic_block``).
    """
    _block_agent_step(W, 1, 0, X, Z, R, C, obs, noise, vo, ko, info)
