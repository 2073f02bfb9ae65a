"""Structure (issue #16): one layout table per packed array, controllers' own compiled forms, one registry of
controller names, the generic path's servo-loop perturbations equal to the kernel's, agents on public API."""

from __future__ import annotations

import ast
import pickle
from pathlib import Path

import numpy as np
import pytest

from pdr_gym import servo as S
from pdr_gym.controllers import CONTROLLER_NAMES, CONTROLLERS, Controller, FuzzyController, PDController, make_controller
from pdr_gym.envs.config import BASELINES, EnvConfig
from pdr_gym.envs.core import INFO_FIELDS, STATE_FIELDS, TrackingCore

ROOT = Path(__file__).resolve().parent.parent

# the kernel's column constant of every field (the kernel reads and writes these columns)
X_CONST = {"d": S.X_D, "v": S.X_V, "t": S.X_T, "err_now": S.X_ERR, "base_force": S.X_BASE, "applied": S.X_APPL,
           "residual": S.X_RES, "sq_err": S.X_SQE, "max_err": S.X_MAXE, "sq_force": S.X_SQF, "push": S.X_PUSH,
           "action": S.X_ACT, "reward": S.X_REW, "duration": S.X_DUR, "prev_action": S.X_PREV, "sigma_pos": S.X_SIGP, "sigma_vel": S.X_SIGV,
           "sigma_act": S.X_SIGA, "lag": S.X_LAG, "filter_alpha": S.X_FALPHA, "q_act": S.X_QACT,
           "filter_state": S.X_FILT, "hist_meas": S.NX}
Z_CONST = {"status": S.Z_STATUS, "steps": S.Z_STEPS, "max_steps": S.Z_MAXSTEPS, "nseg": S.Z_NSEG, "term": S.Z_TERM,
           "trunc": S.Z_TRUNC, "meas_delay": S.Z_MDELAY, "cmd_delay": S.Z_ADELAY, "ring_head": S.Z_HEAD,
           "segment": S.Z_SEG, "order": S.Z_IDX}


# ---------------------------------------------------------------------------------------------- layout tables
def test_layout_offsets_follow_the_table():
    L = S.Layout((("a", (3,)), ("b", ()), ("c", (2, 4)), ("d", ())))
    assert L.start("a", "b", "c", "d") == (0, 3, 4, 12) and L.width == 13
    assert L.cols("c") == slice(4, 12) and L.span("b", "d") == slice(3, 13)
    np.testing.assert_array_equal(L.pack(a=[1, 2, 3], b=4, c=np.arange(8), d=5), [1, 2, 3, 4, *range(8), 5])
    with pytest.raises(ValueError):
        S.Layout((("a", ()), ("a", (2,))))
    with pytest.raises(ValueError):
        L.pack(a=[1, 2, 3])
    A = np.arange(2 * 13.0).reshape(2, 13)
    v = L.views(A)
    assert v["c"].shape == (2, 2, 4) and v["b"].shape == (2,) and all(np.shares_memory(x, A) for x in v.values())


def test_every_constant_is_its_tables_offset():
    xl = S.x_layout(4, 3)
    assert {n: xl.offset[n] for n in X_CONST} == X_CONST and xl.offset["hist_cmd"] == S.NX + 6 * 4
    assert xl.width == S.NX + 6 * 4 + 3 * 3
    assert {n: S.Z_LAYOUT.offset[n] for n in Z_CONST} == Z_CONST and S.Z_LAYOUT.width == S.NZ
    for k in (1, 11, 40):
        rl = S.r_layout(k)
        vo, ko = S._layout(np.zeros((1, rl.width)))
        assert (vo, ko) == rl.start("via", "knots") and rl.start("plant", "model") == (0, S.N_PARAMS)
    assert S.C_LAYOUT.width == S.NC and S.C_LAYOUT.cols("gains").start == S.C_GAINS
    assert S.C_TASK == slice(S.C_ERR, S.C_PREVOBS + 1) and S.C_PREVOBS == S.C_SHAPE + 1 and S.C_RATEC == S.C_NINT + 1 and S.C_FZSAMPLED == S.C_GAINS + 3 and S.C_FZM == S.C_GAINS + 4
    assert S.W_LAYOUT.width == S.NW and S.W_YV == S.W_Y + 3
    assert S.PARAMS.names == ("rho", "L", "l", "carriage_mass", "platform_mass", "g", "viscous_friction",
                              "coulomb_friction", "coulomb_velocity_eps", "force_limit", "d_min", "d_max")


def _core(n: int = 3, **kw) -> TrackingCore:
    core = TrackingCore(n, EnvConfig(trajectory="random", n_via_points=2, meas_delay=0.004, command_delay=0.002, **kw))
    core.reset_envs(np.arange(n), [np.random.default_rng(10 + i) for i in range(n)], None)
    return core


def test_named_views_share_memory_with_the_packed_arrays_where_the_kernel_writes():
    core = _core()
    st = core.state
    assert set(st.names) == set(STATE_FIELDS)
    xl, rl = S.x_layout(5, 3), S.r_layout(core.k_max)
    for name in st.names:
        view = getattr(st, name)
        assert getattr(core, name) is view  # core.d is core.state.d
        arr, lay = (core.X, xl) if name in xl.offset else (core.Z, S.Z_LAYOUT) if name in S.Z_LAYOUT.offset else (core.R, rl)
        assert np.shares_memory(view, arr), name
        # a unique pattern written through the view lands in the table's columns of the packed array
        pattern = np.arange(1, view.size + 1, dtype=view.dtype).reshape(view.shape) + 1000
        saved = view.copy()
        view[...] = pattern
        np.testing.assert_array_equal(arr[:, lay.cols(name)].reshape(view.shape), pattern, err_msg=name)
        view[...] = saved
    # the kernel writes its results where the views read them
    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, (3, 3))
    reward, term, trunc = core.step(a, np.ones(3, bool))
    np.testing.assert_array_equal(st.reward, reward)
    np.testing.assert_array_equal(st.action, np.clip(a, -1, 1))
    np.testing.assert_array_equal(st.residual, 10.0 * np.clip(a, -1, 1))
    np.testing.assert_array_equal(st.steps, 1)
    np.testing.assert_array_equal(st.ring_head, 10)  # one per plant step (the delayed loop)
    np.testing.assert_allclose(st.t, 0.01, atol=1e-15)
    np.testing.assert_allclose(st.err_now, core.reference()[0] - st.d, rtol=0, atol=1e-15)
    np.testing.assert_allclose(core.obs[:, 0:3], st.d / 0.3, rtol=1e-6)
    np.testing.assert_allclose(core.obs[:, 18:21], st.base_force / 50.0, rtol=1e-6)
    info = core.info_arrays()
    for key, field in INFO_FIELDS:
        np.testing.assert_array_equal(info[key], getattr(st, field))
        np.testing.assert_array_equal(core.info_rows(1)[[k for k, _ in INFO_FIELDS].index(key)], getattr(st, field)[1])
    assert np.shares_memory(core.info_rows(0), core.X)


def test_views_are_rebuilt_after_pickling_and_growing_r():
    core = _core()
    dup = pickle.loads(pickle.dumps(core))
    assert all(np.shares_memory(getattr(dup.state, n), a) for n, a in (("d", dup.X), ("status", dup.Z), ("via", dup.R)))
    assert not np.shares_memory(dup.state.d, core.X)
    via = core.via.copy()
    core.ensure_via_capacity(20)
    assert core.via.shape == (3, 20, 3) and np.shares_memory(core.via, core.R)
    np.testing.assert_array_equal(core.via[:, :via.shape[1]], via)


def test_only_the_core_knows_the_layout():
    """The envs name the core's results; no X_*/Z_*/C_* column constant or packed-array slicing outside the core."""
    for rel in ("pdr_gym/envs/pdr_track.py", "pdr_gym/envs/pdr_track_vector.py", "pdr_gym/envs/sb3.py",
                "pdr_gym/envs/rendering.py", "agents/evaluation.py"):
        tree = ast.parse((ROOT / rel).read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute):
                packed = node.attr in ("X", "Z", "R", "C") and ast.unparse(node.value).endswith("core")
                assert not packed and node.attr[:2] not in ("X_", "Z_", "C_", "W_"), f"{rel}:{node.lineno}: {ast.unparse(node)}"
            if isinstance(node, ast.ImportFrom):
                assert node.module != "pdr_gym.servo" and not any(a.name == "servo" for a in node.names), rel


# ---------------------------------------------------------------------------------------------- compiled forms, registry
def test_servo_imports_no_controller():
    tree = ast.parse((ROOT / "pdr_gym/servo.py").read_text())
    mods = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    mods += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    assert not any("controllers" in (m or "") for m in mods), mods


def test_registry_is_the_single_source_of_names():
    from pdr_gym.agents.evaluate import CONTROLLER_CHOICES, build_parser

    assert CONTROLLER_NAMES == ("fuzzy", "pd", "computed_torque") == tuple(CONTROLLERS)
    assert BASELINES is CONTROLLER_NAMES and CONTROLLER_CHOICES is CONTROLLER_NAMES
    choices = next(a.choices for a in build_parser()._actions if a.dest == "controllers")
    assert tuple(choices) == CONTROLLER_NAMES
    laws = set()
    for name, cls in CONTROLLERS.items():
        assert cls.name == name
        c = make_controller(name)
        assert type(c) is cls and TrackingCore(1, EnvConfig(baseline=name)).compiled
        form = c.kernel_form()
        assert form is not None and form.law not in laws | {S.CTRL_NONE}
        laws.add(form.law)
    # the names are written down once: nowhere else in the library or pdr-eval
    for path in [*(ROOT / "pdr_gym").rglob("*.py"), ROOT / "agents/evaluate.py"]:
        text = path.read_text()
        for literal in ('"fuzzy", "pd", "computed_torque"', "'fuzzy', 'pd', 'computed_torque'"):
            assert literal not in text, path


def test_a_subclass_or_a_user_controller_has_no_compiled_form():
    class Mine(FuzzyController):
        pass

    class Own(Controller):
        def compute(self, d, d_dot, d_ref, d_ref_dot, d_ref_ddot):
            return d_ref - d

    for c in (Mine(), Own()):
        assert c.kernel_form() is None and not TrackingCore(1, EnvConfig(baseline=c)).compiled
        with pytest.raises(TypeError):
            S.pack_controller(c)


# ---------------------------------------------------------------------------------------------- the generic path


PERTURBATIONS = {
    "meas_noise_position": {"meas_noise_position": 2e-4},
    "meas_noise_velocity": {"meas_noise_velocity": 5e-3},
    "meas_filter_cutoff": {"meas_filter_cutoff": 60.0},
    "meas_delay": {"meas_delay": 0.007},
    "command_delay": {"command_delay": 0.005},
    "actuator_noise": {"actuator_noise": 2.0},
    "actuator_lag": {"actuator_lag": 0.004},
    "all": {"meas_noise_position": 1e-4, "meas_noise_velocity": 2e-3, "meas_filter_cutoff": 80.0, "meas_delay": 0.003,
            "command_delay": 0.002, "actuator_noise": 1.0, "actuator_lag": 0.003,
            "pushes": {"count": 2, "force": 5.0, "duration": 0.1}, "obs_noise_position": 1e-4},
}


def _run(baseline, steps: int = 100, n: int = 3, **kw):
    core = TrackingCore(n, EnvConfig(baseline=baseline, trajectory="random", n_via_points=2, **kw))
    rngs = [np.random.default_rng(100 + i) for i in range(n)]
    core.reset_envs(np.arange(n), rngs, None)
    acts = np.random.default_rng(7).uniform(-1, 1, (steps, n, 3))
    hist = []
    for k in range(steps):
        r, _, _ = core.step(acts[k], np.ones(n, bool), rngs)
        hist.append(np.concatenate([core.d, core.v, core.sq_err, core.applied, core.base_force, r[:, None],
                                    core.obs.astype(np.float64)], axis=1))
    return core, np.array(hist)


@pytest.mark.parametrize("name", list(PERTURBATIONS))
@pytest.mark.parametrize("law", ["fuzzy", "pd"])
def test_generic_path_with_perturbations_equals_the_kernel(law, name, user_controller):
    kw = PERTURBATIONS[name]
    inner = make_controller(law)
    steps = 100 if name == "all" else 40  # the delays, the lag and the filter act from the first steps; pushes later
    kernel, hk = _run(law, steps, **kw)
    generic, hg = _run(user_controller(inner), steps, **kw)
    assert kernel.compiled and not generic.compiled
    # same draws, same stages: states to 1e-9 m (rounding of the same equations in another order)
    np.testing.assert_allclose(hg[..., :3], hk[..., :3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(hg[..., 3:6], hk[..., 3:6], rtol=0, atol=1e-7)
    np.testing.assert_allclose(hg[..., 9:15], hk[..., 9:15], rtol=1e-7, atol=1e-6)  # forces (N)
    np.testing.assert_allclose(hg[..., 15], hk[..., 15], rtol=1e-7, atol=1e-9)  # reward
    for field in ("q_act", "filter_state", "hist_meas", "hist_cmd", "ring_head", "status", "steps"):
        np.testing.assert_allclose(getattr(generic, field), getattr(kernel, field), rtol=0, atol=1e-7, err_msg=field)
    # and the perturbation does something (the fuzzy law ignores the velocity)
    _, plain = _run(law, steps)
    assert (np.max(np.abs(plain[..., :3] - hk[..., :3])) > 1e-7) != (law == "fuzzy" and name == "meas_noise_velocity")


def test_generic_flag_runs_a_built_in_law_on_the_reference_path(user_controller):
    a = TrackingCore(2, EnvConfig(trajectory="random", n_via_points=1, actuator_lag=0.003), generic=True)
    b = TrackingCore(2, EnvConfig(baseline=user_controller(FuzzyController()), trajectory="random", n_via_points=1,
                                  actuator_lag=0.003))
    assert not a.compiled and not b.compiled
    for core in (a, b):
        core.reset_envs([0, 1], [np.random.default_rng(i) for i in range(2)], None)
        for _ in range(20):
            core.step(np.full((2, 3), 0.2), np.ones(2, bool))
    np.testing.assert_array_equal(a.X, b.X)


def test_rollout_is_the_cores_generic_path():
    from pdr_gym.rollout import rollout
    from pdr_gym.trajectory import paper_trajectory

    tr = paper_trajectory(segment_time=0.5)
    ref = rollout(PDController(), tr, duration=0.3)
    core = TrackingCore(1, EnvConfig(baseline="pd", segment_time=0.5, sim_freq=1000.0, control_freq=1000.0,
                                     min_elevation=0.0), generic=True)
    core.reset_envs([0], [np.random.default_rng(0)], None, trajectory=tr)
    for k in range(300):
        core.step(np.zeros((1, 3)), np.ones(1, bool))
        np.testing.assert_array_equal(core.d[0], ref.d[k + 1])
    assert ref.termination == "" and ref.d.shape == (301, 3)


# ---------------------------------------------------------------------------------------------- public API
def test_core_public_queries():
    core = _core(2)
    pos, vel, acc = core.reference()
    tr = core.trajectory(1)
    p1, v1, a1 = tr.evaluate(core.t[1])
    np.testing.assert_allclose(pos[1], p1, atol=1e-15)
    np.testing.assert_allclose(vel[1], v1, atol=1e-15)
    np.testing.assert_allclose(acc[1], a1, atol=1e-12)
    assert core.termination_reason(0) == ""
    from pdr_gym.envs import STATUS_NAMES

    core.status[0] = S.STATUS_SINGULAR
    assert core.termination_reason(0) == STATUS_NAMES[S.STATUS_SINGULAR] == "near_singular"


def test_vector_and_sb3_envs_render_robot_0_as_the_single_env_does():
    import gymnasium as gym

    from pdr_gym.envs.sb3 import PDRTrackSB3VecEnv

    kw = dict(trajectory="random", n_via_points=1)
    e = gym.make("PDR-Track-v0", render_mode="rgb_array", **kw)
    v = gym.make_vec("PDR-Track-v0", num_envs=2, render_mode="rgb_array", **kw)
    e.reset(seed=4)
    v.reset(seed=4)
    f_single, f_vec = e.render(), v.render()
    np.testing.assert_array_equal(f_single, f_vec)
    sb = PDRTrackSB3VecEnv(num_envs=2, seed=4, **kw)
    sb.reset()
    np.testing.assert_array_equal(sb.get_images()[0], f_single)


def _library_private_names() -> set[str]:
    names = set()
    for path in (ROOT / "pdr_gym").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            name = None
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = node.name
            elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
                name = node.attr
            elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
                name = node.id
            if name and name.startswith("_") and not name.startswith("__"):
                names.add(name)
    return names


def test_agents_use_only_public_names_of_the_library():
    """No agents/*.py imports an underscore name of pdr_gym or reads a private attribute the library defines."""
    private = _library_private_names()
    assert "_step_generic" in private and "_kernel" in private  # the scan sees the library's private names
    problems = []
    for path in sorted((ROOT / "agents").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            where = f"{path.name}:{getattr(node, 'lineno', 0)}"
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("pdr_gym") \
                    and not (node.module or "").startswith("pdr_gym.agents"):
                parts = node.module.split(".")
                problems += [f"{where} from {node.module} import {a.name}" for a in node.names
                             if a.name.startswith("_") or any(p.startswith("_") for p in parts)]
            elif isinstance(node, ast.Import):
                problems += [f"{where} import {a.name}" for a in node.names
                             if a.name.startswith("pdr_gym") and any(p.startswith("_") for p in a.name.split("."))]
            elif isinstance(node, ast.Attribute) and node.attr in private and ast.unparse(node.value) not in ("self", "cls"):
                problems.append(f"{where} {ast.unparse(node)}")
    assert not problems, problems


def test_library_modules_import_no_private_name_of_another():
    """Nothing in pdr_gym imports an underscore name from another of its modules (the servo modules excepted: servo
    re-exports the modules it is split into), so each layer uses the public API of the layers below it."""
    problems = []
    for path in sorted((ROOT / "pdr_gym").rglob("*.py")):
        module = ".".join(path.relative_to(ROOT).with_suffix("").parts)
        for node in ast.walk(ast.parse(path.read_text())):
            if not (isinstance(node, ast.ImportFrom) and (node.module or "").startswith("pdr_gym")):
                continue
            if module.startswith("pdr_gym.servo") and node.module.startswith("pdr_gym.servo"):
                continue
            problems += [f"{module}:{node.lineno} from {node.module} import {a.name}" for a in node.names
                         if a.name.startswith("_") and a.name != "_compile_notice"]
    assert not problems, problems
