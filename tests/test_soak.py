"""Soak: 10^6 agent steps of the vector env with random actions and randomised plants: no NaN, flat memory."""

import numpy as np

from pdr_gym.envs.pdr_track_vector import PDRTrackVectorEnv


def rss_bytes() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * 4096


def test_million_step_soak_no_nan_no_memory_growth():
    n = 1000
    v = PDRTrackVectorEnv(num_envs=n, trajectory="random", n_via_points=2,
                          randomize={"m_c": 0.5, "m_L": 0.5, "m_MP": 0.5, "viscous_friction": 0.5},
                          residual_scale=40.0, meas_noise_position=1e-4, actuator_noise=2.0)
    v.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (50, n, 3))
    ends = 0
    rss = []
    for k in range(1000):
        obs, r, term, trunc, info = v.step(actions[k % 50])
        if not (np.isfinite(obs).all() and np.isfinite(r).all()):
            raise AssertionError(f"non-finite output at step {k}")
        ends += int(term.sum() + trunc.sum())
        if k in (100, 999):
            rss.append(rss_bytes())
    assert ends > n  # episodes ended and were reset many times
    assert rss[1] - rss[0] < 20 * 2**20, f"memory grew by {(rss[1] - rss[0]) / 2**20:.1f} MiB"
