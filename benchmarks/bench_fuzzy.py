"""Benchmark: exact batched fuzzy evaluator vs scikit-fuzzy's ControlSystemSimulation.compute().

Run ``python benchmarks/bench_fuzzy.py [--quick]``. For batches of N = 1, 1024 and
65536 errors x 3 joints it times :func:`pdr_gym.controllers.fuzzy.mamdani_output`
(one call on the whole ``(N, 3)`` batch) and scikit-fuzzy's per-error
``sim.input['error'] = e; sim.compute()`` (the paper's controller built by
:class:`pdr_gym.controllers.fuzzy_skfuzzy.SkfuzzyFuzzyController`, 0.01 cm grid)
on the same inputs. scikit-fuzzy costs milliseconds per error, so it is timed on
the first ``skfuzzy_samples`` errors of each batch (the cost per error does not
depend on the batch), and the results of both are compared there.

Both are timed with ``time.perf_counter``: the best of several repeats, each a
loop long enough to average out timer resolution. The target is a ratio
>= 10,000 per evaluated error for the batched cases.

:func:`run` returns the rows as dicts so a combined benchmark entry point can
import it.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

try:
    import pdr_gym  # noqa: F401
except ImportError:  # running from a source checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pdr_gym.controllers.fuzzy import mamdani_output
from pdr_gym.controllers.fuzzy_skfuzzy import _NP_MAXIMUM_WARNING, SkfuzzyFuzzyController

__all__ = ["run", "main", "TARGET_RATIO"]

#: Required speed-up per evaluated error, batched cases.
TARGET_RATIO = 10_000.0
BATCHES = (1, 1024, 65536)


def _errors(n: int, seed: int) -> np.ndarray:
    """``(n, 3)`` errors in cm: half uniform in [-50, 50], half in [-3, 3] (where several rules fire)."""
    rng = np.random.default_rng(seed)
    e = rng.uniform(-3.0, 3.0, (n, 3))
    e[::2] = rng.uniform(-50.0, 50.0, e[::2].shape)
    return e


def _best_time(fn: Any, min_time: float, repeats: int) -> float:
    """Best seconds per call of ``fn()`` over ``repeats`` loops of >= ``min_time`` s each."""
    fn()  # warm-up
    t0 = time.perf_counter()
    fn()
    one = max(time.perf_counter() - t0, 1e-7)
    loops = max(1, int(min_time / one))
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(loops):
            fn()
        best = min(best, (time.perf_counter() - t0) / loops)
    return best


def run(quick: bool = False) -> list[dict[str, Any]]:
    """Time the fast evaluator against scikit-fuzzy; one dict per batch size.

    Keys: ``n_batch``, ``n_errors`` (= 3 n_batch), ``fast_s_per_call``,
    ``fast_ns_per_error``, ``skfuzzy_samples``, ``skfuzzy_us_per_error``,
    ``ratio`` (skfuzzy time per error / fast time per error) and
    ``max_abs_diff`` (output units, on the skfuzzy samples).
    """
    min_time, repeats = (0.05, 3) if quick else (0.25, 5)
    n_sk = 30 if quick else 150
    ref = SkfuzzyFuzzyController()
    sims = ref.simulations
    rows: list[dict[str, Any]] = []
    for i, n in enumerate(BATCHES):
        e = _errors(n, seed=i)
        fast_s = _best_time(lambda: mamdani_output(e), min_time, repeats)
        fast_out = mamdani_output(e)

        flat = [(float(v), j) for row in e for j, v in enumerate(row)][:n_sk]
        sk_out = np.empty(len(flat))
        sk_best = float("inf")
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=_NP_MAXIMUM_WARNING, category=DeprecationWarning)
            for _ in range(2 if quick else 3):
                t0 = time.perf_counter()
                for m, (v, j) in enumerate(flat):
                    sim = sims[j]
                    sim.input["error"] = v
                    sim.compute()
                    sk_out[m] = sim.output.get("output", 0.0)
                sk_best = min(sk_best, (time.perf_counter() - t0) / len(flat))
        fast_flat = fast_out.reshape(-1)[: len(flat)]
        per_err_fast = fast_s / (3 * n)
        rows.append(
            {
                "n_batch": n,
                "n_errors": 3 * n,
                "fast_s_per_call": fast_s,
                "fast_ns_per_error": per_err_fast * 1e9,
                "skfuzzy_samples": len(flat),
                "skfuzzy_us_per_error": sk_best * 1e6,
                "ratio": sk_best / per_err_fast,
                "max_abs_diff": float(np.max(np.abs(fast_flat - sk_out))),
            }
        )
    return rows


def format_table(rows: list[dict[str, Any]]) -> str:
    """The rows of :func:`run` as a fixed-width text table."""
    head = (
        f"{'N x 3':>11} {'fast/call':>11} {'fast/error':>11} {'skfuzzy/error':>14} "
        f"{'ratio':>10} {'max|diff|':>10}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['n_batch']:>7d} x 3 {r['fast_s_per_call'] * 1e6:>8.1f} us {r['fast_ns_per_error']:>8.1f} ns "
            f"{r['skfuzzy_us_per_error']:>11.1f} us {r['ratio']:>9.0f}x {r['max_abs_diff']:>10.1e}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats and skfuzzy samples")
    args = parser.parse_args(argv)
    rows = run(quick=args.quick)
    print("Mamdani fuzzy baseline (paper section 5): exact numpy evaluator vs scikit-fuzzy compute()")
    print(format_table(rows))
    batched = [r for r in rows if r["n_batch"] > 1]
    worst = min(r["ratio"] for r in batched)
    ok = "meets" if worst >= TARGET_RATIO else "MISSES"
    print(
        f"achieved ratio (batched, per evaluated error): {worst:,.0f}x at worst, "
        f"{max(r['ratio'] for r in batched):,.0f}x at best; {ok} the {TARGET_RATIO:,.0f}x target"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
