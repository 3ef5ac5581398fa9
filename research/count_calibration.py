"""Is the planner's count belief calibrated? In the declare task (docs/hidden-count.md) the
Bayesian planner declares once its P(a source remains) falls below ``stop_risk``; if that
probability is right, the premature declarations of a suite number about the sum of it over the
declarations. This runs the planner on the hidden_count.py suite and prints both.

    nice -n 10 .venv/bin/python research/count_calibration.py --map-seed 7 --episodes 300
    nice -n 10 .venv/bin/python research/count_calibration.py --map-seed 11 --maps 1200 --episodes 600

Maps: the paper's generator with counts 1-4, --maps maps of seed --map-seed (wind --wind), the
second half the test split; suite: the first --episodes of the 10,000 of --suite-seed, N = 2,
cap 1000 (with the defaults, hidden_count.py's suite). Few maps make a small sample of places:
the premature count of 20 test maps follows the few sources that sit where the search leaves its
last cells, so --maps of hundreds measures the belief over the maps' prior.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from plumetrace.envs.declare import DECLARE
from plumetrace.policies.bayes import BayesConfig, BayesPolicy


class RiskAtDeclaration(BayesPolicy):
    """The planner, keeping P(a source remains) of every episode's declaration (``declared_p``;
    0 where every slot was found: nothing can remain). The runner steps an ended episode's row
    until it drops it, so a row counts only its first declaration."""

    declared_p: list[float]

    def initial_state(self, n_envs: int):
        self.counted = np.zeros(n_envs, bool)
        return super().initial_state(n_envs)

    def select_rows(self, state, rows):
        self.counted = self.counted[rows]
        return super().select_rows(state, rows)

    def act(self, observation, state, episode_start, env_state=None, reward=None):
        actions, state = super().act(observation, state, episode_start, env_state, reward)
        self.counted[np.asarray(episode_start, bool)] = False
        new = (np.asarray(actions) == DECLARE).any(axis=1) & ~self.counted
        self.counted |= new
        p = np.where(state.ended, 0.0, state.finds.p_remain)
        self.declared_p.extend(p[new].tolist())
        return actions, state


def calibration(dataset, suite, stop_risk: float) -> dict:
    """The planner's declarations on the suite: premature ones, and the sum of its P(a source
    remains) at them."""
    from plumetrace.evaluation.runner import run_suite, suite_task

    policy = RiskAtDeclaration(suite_task(suite, dataset), config=BayesConfig(stop_risk=stop_risk))
    policy.declared_p = []
    r = run_suite(policy, suite, dataset, progress=False)
    return {
        "episodes": int(r.n_episodes),
        "declared": int(r.declared.sum()),
        "premature": int((r.declared & ~r.success).sum()),
        "expected_premature": float(np.sum(policy.declared_p)),
        "declarations_seen": len(policy.declared_p),
        "success": float(r.success.mean()),
        "declare_steps_mean": float(r.steps[r.declared].mean()) if r.declared.any() else None,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--map-seed", type=int, default=0, help="seed of the generated maps (default 0)")
    p.add_argument("--maps", type=int, default=40, help="maps generated; the second half is the test split")
    p.add_argument("--wind", type=float, default=0.0, help="wind heading of the maps, degrees (default 0)")
    p.add_argument("--suite-seed", type=int, default=1, help="seed of the suite (default 1)")
    p.add_argument("--episodes", type=int, default=300, help="the suite's first episodes run")
    p.add_argument("--risk", type=float, default=0.003, help="BayesConfig.stop_risk (default 0.003)")
    args = p.parse_args()

    from plumetrace.evaluation.suite import make_suite
    from plumetrace.scenarios import GeneratorConfig, generate

    maps = GeneratorConfig(n_sources=1, max_sources=4, seed=args.map_seed, wind_direction=args.wind)
    maps = replace(maps, n_maps=args.maps, n_train=args.maps // 2)
    dataset = generate(maps)
    suite = make_suite(dataset, n_episodes=10000, n_agents=2, max_steps=1000, seed=args.suite_seed, task="declare")
    out = calibration(dataset, suite.select(slice(0, args.episodes)), args.risk)
    print(
        f"maps {args.maps} of seed {args.map_seed}, wind {args.wind:g}, suite seed {args.suite_seed}: "
        f"{out['episodes']} episodes, {out['declared']} declared, {out['premature']} premature, "
        f"expected by the planner {out['expected_premature']:.2f}; success {100 * out['success']:.2f} %, "
        f"steps to declaration {out['declare_steps_mean']:.2f}"
    )


if __name__ == "__main__":
    main()
