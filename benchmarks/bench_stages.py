"""Where the servo kernel's plant step goes: each compiled stage timed on one block of robots; one process.

    python benchmarks/bench_stages.py                        # PDR-Track-v0's task, a block of 32 lanes and of 1
    python benchmarks/bench_stages.py --instructions --json docs/figures/stages.json --plot docs/figures/stages.png
    python benchmarks/bench_stages.py --instructions --readme README.md   # the table between README's stages markers
    python benchmarks/bench_stages.py --lanes 32 --integrators rk4 const_accel   # the default and the fast path

The kernel (:mod:`pdr_gym.servo`) runs an agent step of a block of robots as ``n_sub`` plant steps, each a sequence
of branch-free stages over the block's lanes (the scratch array ``W``). This benchmark fills one block's ``W`` from a
real batch (``TrackingCore`` of the env's task, random trajectories, reset and stepped ``--warm-steps`` agent steps
with random actions, so that the robots are mid-trajectory) with the kernel's own stages (``_gather``,
``_reference_blk``, ``_measure_exact``), then times each stage alone, called ``--calls`` times in a compiled loop
(``W`` restored before each timed loop; the best of ``--repeats`` rounds, in which these loops and the whole
kernel's below alternate), in nanoseconds per robot per call:

* ``reference``: the quintic reference at the lanes' time (``_reference_blk``);
* ``plant step``: error sums, the controller's measurement and baseline, the command (``_plant_step`` of the
  unperturbed servo loop, v0's and v1's: no measurement noise, delays or actuator lag); of which
  ``baseline`` (``_baseline_blk``: the fuzzy law in v0);
* ``integrate``: saturation, the integrator, the pose check and the masked update (``_integrate_blk``), as every
  plant step of an agent step but the first runs it (``posed``: the first acceleration takes the pose the last check
  kept); of which ``integrator step`` (the default RK4, ``_rk4_blk``: four accelerations and the stage sums; with
  ``--integrators`` also the fast path ``const_accel``, ``_const_accel_blk``: one acceleration and the update, or
  ``euler``; posed as well), ``acceleration`` (one ``_accel_blk``: forward kinematics, Jacobian, the 3x3 solve),
  ``acceleration, posed`` (one ``_accel_blk`` from the kept pose: Jacobian and solve) and ``elevation``
  (``_elevation_blk``: the pose check's forward kinematics, keeping the pose).

Each block size of ``--lanes`` is profiled with each integrator of ``--integrators`` (a column each; the task's
configuration with ``integrator=`` set).

One plant step is ``reference + plant step + integrate``. Against it, the whole kernel on the same robots
(``servo._servo_serial`` on a batch of ``--lanes`` robots, called through its compiled entry as the env calls it):
an agent step with the task's ``n_sub`` plant steps minus one with none (``n_sub = 0``: the call with its ten
arrays, the actions, gather, write-back), over ``n_sub``, and the call alone (a compiled function that takes the
same ten arrays and returns); ``parts / whole`` near 1 says the stages timed alone are what the kernel spends.
Each part's share is of the plant step.

The stage loops are compiled here, when the benchmark starts, and call the stages' own compiled code (the shipped
kernels where this host runs them, else numba's build for this machine: the header's ``kernels`` line).

``--instructions`` also counts the vector floating-point instructions of one acceleration (``_accel_blk``'s vector
code, compiled afresh for this machine, since numba shows no code it loaded from a cache): multiply-class (``vmul``
and the fused multiply-adds), add-class (``vadd``, ``vsub``, ``vmin``, ``vmax``) and divisions and square roots, per
robot (an instruction of ``ymm`` registers does 4 robots, of ``zmm`` 8). The count includes the Coulomb-friction
loop, which the paper's robot skips: one division (the smoothing velocity's reciprocal) and two products a joint
for a vector of robots, 0.25 and 1.5 of a robot's with ymm registers. A core that issues ``--fma-pipes``
multiply-class instructions a cycle (two on most x86 cores) needs at least ``multiply-class / fma-pipes`` cycles a
robot for them: a floor of what that arithmetic can cost on this CPU, at the clock ``/proc/cpuinfo`` reports.
"""

from __future__ import annotations

import argparse
import json
import platform
import re
import sys
import time
import warnings
from pathlib import Path
from typing import Any, Callable

import gymnasium as gym
import numba as nb
import numpy as np

import pdr_gym  # noqa: F401  (registers the envs)
from pdr_gym import dynamics, kernel_cache, servo as S
from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import TrackingCore

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:  # the other benchmarks (run from anywhere, or loaded by file)
    sys.path.insert(0, str(HERE))
from bench_single import _best  # noqa: E402  (each loop's best over the rounds, the loops alternating in a round)

#: The README block ``--readme`` rewrites.
README_MARKERS = ("<!-- stages:begin -->", "<!-- stages:end -->")
#: The timed stages, in the table's order, and the plant step's three parts (the others are inside one of them).
STAGES = ("reference", "plant step", "baseline", "integrate", "integrator step", "acceleration", "acceleration, posed",
          "elevation")
#: The integrators a profile can take (the env's ``integrator=``, :data:`pdr_gym.dynamics.INTEGRATORS`), and the
#: accelerations one step of each evaluates.
INTEGRATORS = {"rk4": 4, "const_accel": 1, "euler": 1}
assert set(INTEGRATORS) == set(dynamics.INTEGRATORS), "an integrator the stage profile does not know"
PARTS = ("reference", "plant step", "integrate")


@nb.njit(cache=False)
def _nothing(X, Z, R, C, obs, act, stepping, noise, work, info):
    """The kernel's ten arrays taken and nothing done: what a call of the kernel costs before its first stage."""
    return -1


@nb.njit(cache=False)
def _loop_reference(W, n, Z, R, vo, ko, calls):
    for _ in range(calls):
        S._reference_blk(W, n, 0, Z, R, vo, ko)


@nb.njit(cache=False)
def _loop_plant_step(W, n, C, ctrl, calls):
    for _ in range(calls):
        S._plant_step(W, n, C, ctrl, False)


@nb.njit(cache=False)
def _loop_baseline(W, n, C, ctrl, calls):
    for _ in range(calls):
        S._baseline_blk(W, n, C, ctrl)


@nb.njit(cache=False)
def _loop_integrate(W, n, C, coulomb, calls):
    for _ in range(calls):
        for j in range(n):  # every lane live (a lane the pose check stops would skip nothing: the loops are branch-free)
            W[S.W_ALIVE * S.BLOCK + j] = 1.0
        S._integrate_blk(W, n, C, coulomb, True)


@nb.njit(cache=False)
def _loop_integrator_step(W, n, h, coulomb, method, calls):
    for _ in range(calls):
        if method == S.METHOD_CONST_ACCEL:
            S._const_accel_blk(W, n, h, coulomb, True)
        elif method == S.METHOD_EULER:
            S._euler_blk(W, n, h, coulomb, True)
        else:
            S._rk4_blk(W, n, h, coulomb, True)


@nb.njit(cache=False)
def _loop_accel(W, n, coulomb, posed, calls):
    for _ in range(calls):
        S._accel_blk(W, n, coulomb, posed)


@nb.njit(cache=False)
def _loop_elevation(W, n, calls):
    for _ in range(calls):
        S._elevation_blk(W, n)


def task_core(env_id: str, lanes: int, warm_steps: int, integrator: str | None = None) -> TrackingCore:
    """A batch of ``lanes`` robots of ``env_id``'s task (random trajectories; ``integrator`` if given, else the
    task's), reset and stepped ``warm_steps``."""
    kwargs = {k: v for k, v in gym.spec(env_id).kwargs.items() if k != "max_episode_steps"}
    kwargs["trajectory"] = "random"
    if integrator is not None:
        kwargs["integrator"] = integrator
    core = TrackingCore(lanes, EnvConfig.from_kwargs(**kwargs))
    core.reset_envs(np.arange(lanes), [np.random.default_rng(i) for i in range(lanes)], None)
    rng = np.random.default_rng(lanes)
    stepping = np.ones(lanes, dtype=bool)
    for _ in range(warm_steps):
        core.advance(rng.uniform(-1, 1, (lanes, 3)), stepping)
    return core


def block_of(core: TrackingCore) -> tuple[np.ndarray, bool]:
    """Block 0's scratch ``W`` at the start of a plant step (state gathered, reference at the lanes' time, the
    controller measuring the state), and whether any robot has Coulomb friction: what ``_servo_block`` has made
    when it calls its first ``_plant_step``."""
    n = min(core.n, S.BLOCK)
    W = np.zeros(S.NW * S.BLOCK)
    S._index_stepping(core.Z, np.ones(core.n, dtype=bool))
    vo, ko = S._layout(core.R)
    coulomb = S._gather(W, n, 0, core.X, core.Z, core.R, vo, ko, S._reads_model(core.C))
    S._reference_blk(W, n, 0, core.Z, core.R, vo, ko)
    S._measure_exact(W, n)
    return W, bool(coulomb)


def stage_loops(core: TrackingCore, calls: int) -> dict[str, Callable[[], float]]:
    """A timed loop of each of :data:`STAGES` on block 0 of ``core``: ``calls`` calls, ns per robot per call (``W``
    restored first)."""
    n = min(core.n, S.BLOCK)
    W0, coulomb = block_of(core)
    W = W0.copy()
    Z, R, C = core.Z, core.R, core.C
    vo, ko = S._layout(R)
    ctrl = int(C[S.C_CTRL])
    h = float(C[S.C_DT]) / int(C[S.C_NINT])
    method = int(C[S.C_METHOD])
    S._plant_step(W0, n, C, ctrl, False)  # the baseline and the command the integrator stages take
    for k in range(3):  # the pose check of the state, which keeps its pose, as a plant step after the first finds it
        W0[(S.W_ND + k) * S.BLOCK:(S.W_ND + k + 1) * S.BLOCK] = W0[(S.W_D + k) * S.BLOCK:(S.W_D + k + 1) * S.BLOCK]
        W0[(S.W_SD + k) * S.BLOCK:(S.W_SD + k + 1) * S.BLOCK] = W0[(S.W_D + k) * S.BLOCK:(S.W_D + k + 1) * S.BLOCK]
        W0[(S.W_SV + k) * S.BLOCK:(S.W_SV + k + 1) * S.BLOCK] = W0[(S.W_V + k) * S.BLOCK:(S.W_V + k + 1) * S.BLOCK]
    S._elevation_blk(W0, n)
    stages: dict[str, Callable[[int], None]] = {
        "reference": lambda k: _loop_reference(W, n, Z, R, vo, ko, k),
        "plant step": lambda k: _loop_plant_step(W, n, C, ctrl, k),
        "baseline": lambda k: _loop_baseline(W, n, C, ctrl, k),
        "integrate": lambda k: _loop_integrate(W, n, C, coulomb, k),
        "integrator step": lambda k: _loop_integrator_step(W, n, h, coulomb, method, k),
        "acceleration": lambda k: _loop_accel(W, n, coulomb, False, k),
        "acceleration, posed": lambda k: _loop_accel(W, n, coulomb, True, k),
        "elevation": lambda k: _loop_elevation(W, n, k),
    }

    def timed(stage: Callable[[int], None]) -> Callable[[], float]:
        def run() -> float:
            W[:] = W0
            t0 = time.perf_counter()
            stage(calls)
            return (time.perf_counter() - t0) / calls / n * 1e9
        return run

    for stage in stages.values():  # compile (and load what the stages run)
        W[:] = W0
        stage(1)
    return {name: timed(stage) for name, stage in stages.items()}


def whole_loops(core: TrackingCore, calls: int) -> dict[str, Callable[[], float]]:
    """Timed loops of the serial kernel on ``core``'s robots (through its compiled entry, as the env's
    ``advance_all`` calls it), ``calls`` agent steps each, ns per robot: ``agent step`` with the task's ``n_sub``
    plant steps, ``no plant steps`` with ``n_sub = 0``, and ``call`` a compiled function that takes the kernel's
    ten arrays and does nothing (the call's own cost). The batch is restored after each loop."""
    idle = core.C.copy()
    idle[S.C_NSUB] = 0
    act = np.random.default_rng(1).uniform(-1, 1, (core.n, 3))
    stepping = np.ones(core.n, dtype=bool)
    X0, Z0 = core.X.copy(), core.Z.copy()
    args = (core.X, core.Z, core.R, core.C, core.obs, act, stepping, core._no_noise, core._work, S.NO_INFO)
    entry = S.compiled_entry(S._servo_serial, *args)
    nothing = S.compiled_entry(_nothing, *args)

    def loop(kernel: Any, C: np.ndarray) -> Callable[[], float]:
        def run() -> float:
            t0 = time.perf_counter()
            for _ in range(calls):
                kernel(core.X, core.Z, core.R, C, core.obs, act, stepping, core._no_noise, core._work, S.NO_INFO)
            t = (time.perf_counter() - t0) / calls / core.n * 1e9
            core.X[:], core.Z[:] = X0, Z0
            return t
        return run

    loops = {"agent step": loop(entry, core.C), "no plant steps": loop(entry, idle), "call": loop(nothing, core.C)}
    for run in loops.values():  # load
        run()
    return loops


def profile(env_id: str, lanes: int, calls: int, repeats: int, warm_steps: int,
            integrator: str = "rk4") -> dict[str, Any]:
    """Each of :data:`STAGES` (:func:`stage_loops`) and the whole kernel (:func:`whole_loops`, a tenth of the calls)
    on a block of ``lanes`` robots of ``env_id``'s task with ``integrator``, the best of ``repeats`` rounds; all loops
    alternate within a round, so that a noisy machine slows all alike."""
    core = task_core(env_id, lanes, warm_steps, integrator)
    stage, whole = stage_loops(core, calls), whole_loops(core, max(1, calls // 10))
    best = _best({**stage, **whole}, repeats)
    ns = {k: best[k] for k in stage}
    n_sub = int(core.C[S.C_NSUB])
    kernel = {"n_sub": n_sub, "agent_step": best["agent step"], "agent_step_no_plant_steps": best["no plant steps"],
              "plant_step": (best["agent step"] - best["no plant steps"]) / n_sub,
              "call_with_ten_arrays": best["call"]}
    parts = sum(ns[p] for p in PARTS)
    return {"env_id": env_id, "lanes": lanes, "integrator": integrator, "ns_per_robot": ns, "plant_step_parts": parts,
            "shares": {k: v / parts for k, v in ns.items()}, "whole": kernel,
            "parts_over_whole": parts / kernel["plant_step"]}


_MUL = re.compile(r"^v(mul|fn?m(add|sub)\d{3})pd$")
_ADD = re.compile(r"^v(add|sub|min|max)pd$")
_DIV = re.compile(r"^v(div|sqrt)pd$")


def count_vector_fp(asm: str) -> dict[str, float]:
    """Vector double-precision instructions of ``asm`` (AT&T syntax) on ``ymm``/``zmm`` registers, per lane:
    multiply-class, add-class, division and square root (``xmm`` and scalar ones, the lane loop's remainder, are
    left out)."""
    out = {"multiply-class": 0.0, "add-class": 0.0, "divide/sqrt": 0.0}
    for line in asm.splitlines():
        parts = line.split(None, 1)
        if len(parts) < 2 or parts[0].startswith((".", "#")):
            continue
        op, operands = parts
        lanes = 8 if "%zmm" in operands else 4 if "%ymm" in operands else 0
        if not lanes:
            continue
        for key, pattern in (("multiply-class", _MUL), ("add-class", _ADD), ("divide/sqrt", _DIV)):
            if pattern.match(op):
                out[key] += 1.0 / lanes
    return out


def _clock_ghz() -> float | None:
    try:
        mhz = [float(line.split(":")[1]) for line in Path("/proc/cpuinfo").read_text().splitlines()
               if line.startswith("cpu MHz")]
    except OSError:
        return None
    return max(mhz) / 1000.0 if mhz else None


def accel_instructions(fma_pipes: int) -> dict[str, Any]:
    """:func:`count_vector_fp` of one acceleration (``_accel_blk``, compiled afresh for this machine; its loop that
    computes the pose, and apart its loop from the kept pose, ``per_robot_posed``), and the cycles (and ns, at
    :func:`_clock_ghz`) a robot the first's multiply-class instructions need at ``fma_pipes`` a cycle."""
    def counts(posed: bool) -> dict[str, float]:  # ``posed`` a literal: the other loop is not compiled
        argtypes = (*(nb.typeof(a) for a in (np.zeros(S.NW * S.BLOCK), S.BLOCK, False)), nb.types.literal(posed))
        return count_vector_fp(kernel_cache.fresh_asm(S._accel_blk, argtypes))

    full = counts(False)
    cycles = full["multiply-class"] / fma_pipes
    ghz = _clock_ghz()
    return {"per_robot": full, "per_robot_posed": counts(True), "fma_pipes": fma_pipes, "floor_cycles": cycles,
            "clock_ghz": ghz, "floor_ns": cycles / ghz if ghz else None}


def plot(rows: list[dict[str, Any]], path: str, instructions: dict[str, Any] | None = None) -> None:
    """A panel per block size: the plant step's parts stacked (ns per robot), the stages inside them beside it, the
    whole kernel's plant step, and (with ``instructions``) the four accelerations' multiply-class floor."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(rows), figsize=(4.6 * len(rows), 4.0), squeeze=False)
    colours = {"reference": "#8da0cb", "plant step": "#66c2a5", "integrate": "#fc8d62"}
    inner = {"baseline": "plant step", "integrator step": "integrate", "acceleration": "integrate",
             "acceleration, posed": "integrate", "elevation": "integrate"}
    for ax, r in zip(axes[0], rows):
        ns = r["ns_per_robot"]
        bottom = 0.0
        for p in PARTS:
            ax.bar(0, ns[p], bottom=bottom, color=colours[p], label=p)
            bottom += ns[p]
        evals = INTEGRATORS[r["integrator"]]  # the accelerations of one integrator step
        for i, (s, parent) in enumerate(inner.items(), start=1):
            ax.bar(i, ns[s] * (evals if s == "acceleration" else 1), color=colours[parent], alpha=0.55, hatch="//")
        ax.axhline(r["whole"]["plant_step"], color="k", lw=1, ls="--", label="whole kernel, per plant step")
        if instructions is not None and instructions["floor_ns"] is not None and r["lanes"] >= S.BLOCK:
            ax.plot([2.6, 3.4], [evals * instructions["floor_ns"]] * 2, color="k", lw=2,
                    label="the step's accelerations' multiply floor")
        ax.set_xticks(range(6), ["plant step", "baseline", _integrator_name(r["integrator"]),
                                 f"{evals} x accel.", "accel., posed", "elevation"], rotation=30)
        ax.set_ylabel("ns per robot")
        ax.set_title(_column(r), fontsize=10)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _integrator_name(integrator: str) -> str:
    return "RK4" if integrator == "rk4" else integrator


def _column(r: dict[str, Any]) -> str:
    """A profile's column head: the task, the block's lanes, the integrator."""
    return f"{r['env_id']}, {r['lanes']} lane{'s' if r['lanes'] > 1 else ''}, {_integrator_name(r['integrator'])}"


def format_table(rows: list[dict[str, Any]], instructions: dict[str, Any] | None) -> str:
    """The profiles as a markdown table (ns per robot per call, each stage's share of the plant step), and the
    acceleration's instruction count."""
    lines = ["| stage (ns per robot per call, share of the plant step) | "
             + " | ".join(_column(r) for r in rows) + " |",
             "|---|" + "---|" * len(rows)]
    for s in STAGES:
        lines.append(f"| {s} | " + " | ".join(f"{r['ns_per_robot'][s]:.1f} ({100 * r['shares'][s]:.0f} %)"
                                              for r in rows) + " |")
    lines += ["| plant step (reference + plant step + integrate) | "
              + " | ".join(f"{r['plant_step_parts']:.1f}" for r in rows) + " |",
              "| whole kernel, per plant step | " + " | ".join(f"{r['whole']['plant_step']:.1f}" for r in rows) + " |",
              "| whole kernel, an agent step's rest (the call, actions, gather, write-back) | "
              + " | ".join(f"{r['whole']['agent_step_no_plant_steps']:.1f}" for r in rows) + " |",
              "| of which the call (a compiled function taking the kernel's ten arrays) | "
              + " | ".join(f"{r['whole']['call_with_ten_arrays']:.1f}" for r in rows) + " |",
              "| parts / whole | " + " | ".join(f"{r['parts_over_whole']:.2f}" for r in rows) + " |"]
    if instructions is not None:
        c, p = instructions["per_robot"], instructions["per_robot_posed"]
        floor = (f", {instructions['floor_ns']:.1f} ns at {instructions['clock_ghz']:.2f} GHz"
                 if instructions["floor_ns"] is not None else "")
        lines += ["", f"One acceleration's vector instructions per robot: {c['multiply-class']:.1f} multiply-class, "
                      f"{c['add-class']:.1f} add-class, {c['divide/sqrt']:.2f} divide/sqrt; at "
                      f"{instructions['fma_pipes']} multiply-class a cycle at least "
                      f"{instructions['floor_cycles']:.1f} cycles a robot{floor}. From the kept pose (posed): "
                      f"{p['multiply-class']:.1f} multiply-class, {p['add-class']:.1f} add-class, "
                      f"{p['divide/sqrt']:.2f} divide/sqrt."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env-id", default="PDR-Track-v0", help="the task whose configuration fills the block")
    ap.add_argument("--lanes", type=int, nargs="+", default=[S.BLOCK, 1],
                    help=f"robots in the block (at most servo.BLOCK = {S.BLOCK}; default {S.BLOCK} 1)")
    ap.add_argument("--integrators", nargs="+", default=["rk4"], choices=tuple(INTEGRATORS),
                    help="the integrators each block size is profiled with (default rk4, the default's)")
    ap.add_argument("--calls", type=int, default=400, help="stage calls a timed loop (default 400)")
    ap.add_argument("--repeats", type=int, default=30, help="rounds; each loop's best is kept (default 30)")
    ap.add_argument("--warm-steps", type=int, default=20, help="agent steps before the block is filled (default 20)")
    ap.add_argument("--instructions", action="store_true",
                    help="count one acceleration's vector floating-point instructions (its arithmetic's floor)")
    ap.add_argument("--fma-pipes", type=int, default=2, help="multiply-class instructions a core issues a cycle (2)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--plot", default=None, help="a figure of the plant step's parts (png)")
    ap.add_argument("--readme", default=None, metavar="FILE", help="rewrite the table between the stages markers")
    args = ap.parse_args(argv)
    bad = [n for n in args.lanes if not 1 <= n <= S.BLOCK]
    if bad:
        ap.error(f"--lanes must be between 1 and servo.BLOCK = {S.BLOCK}, got {bad}")
    head = f"{platform.processor() or platform.machine()}, kernels: {kernel_cache.shipped_state()}"
    print(head)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # v0 is not the newest version
        rows = [profile(args.env_id, n, args.calls, args.repeats, args.warm_steps, integrator)
                for integrator in args.integrators for n in args.lanes]
    instructions = accel_instructions(args.fma_pipes) if args.instructions else None
    command = "python benchmarks/bench_stages.py " + " ".join(argv if argv is not None else sys.argv[1:])
    table = format_table(rows, instructions)
    print(table)
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": head, "command": command.strip(), "profiles": rows,
                                               "accel_instructions": instructions}, indent=2))
    if args.readme:
        from pdr_gym.agents.results import update_readme

        update_readme(args.readme, f"`{command.strip()}` on {head}:\n\n{table}", *README_MARKERS)
    if args.plot:
        plot(rows, args.plot, instructions)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
