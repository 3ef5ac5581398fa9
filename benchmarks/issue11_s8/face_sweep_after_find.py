"""Experiment: after the first find, free (probing) agents sweep the downwind face x = nx-1
(their half of it, nearest unvisited cell first) instead of the probe goals."""
import sys, dataclasses, json, numpy as np
from plumetrace.evaluation.runner import run_suite, suite_task
from plumetrace.evaluation.suite import load_suite
from plumetrace.memory import tune_for_batches
from plumetrace.policies.bayesian import BayesPolicy, BayesConfig
from plumetrace.scenarios import default_dataset
tune_for_batches()

class Sweep(BayesPolicy):
    def _probe(self, st, rows, pos, free, goal, score, cand, cell_logp):
        out = super()._probe(st, rows, pos, free, goal, score, cand, cell_logp)
        L = self.lattice
        nx, ny, nz = self.task.grid_shape
        face = np.flatnonzero(L.coords[:, 0] == nx - 1)
        fc = L.coords[face]
        for i, r in enumerate(rows):
            if st.n_found[r] < 1:
                continue
            for a in range(self.n_agents):
                if not free[i, a]:
                    continue
                half = (fc[:, 1] * self.n_agents) // ny == a
                ok = half & ~st.visited[r, face]
                if not ok.any():
                    ok = ~st.visited[r, face]
                if not ok.any():
                    continue
                d = np.abs(fc - pos[i, a]).sum(1) + np.where(ok, 0, 10**6)
                # snake tie-break: lane y, z up on even lanes
                key = d * 10000 + fc[:, 1] * 100 + np.where(fc[:, 1] % 2 == 0, fc[:, 2], 15 - fc[:, 2])
                out[i, a] = fc[key.argmin()]
        return out

suite = load_suite(sys.argv[1]); ds = default_dataset()
maps = [int(m) for m in sys.argv[2].split(',')] if len(sys.argv) > 2 and sys.argv[2] != 'all' else None
k = np.flatnonzero(np.isin(suite.map_ids, maps)) if maps else np.arange(suite.n_episodes)
suite = dataclasses.replace(suite, map_ids=suite.map_ids[k], starts=suite.starts[k], noise_seeds=suite.noise_seeds[k])
for cls in (BayesPolicy, Sweep):
    pol = cls(suite_task(suite, ds), None, sensor=suite.sensor)
    res = run_suite(pol, suite, ds, batch_size=len(k), progress=False)
    print(cls.__name__, res.steps.mean(), res.success.mean())
    for m in np.unique(suite.map_ids):
        print('  ', m, res.steps[suite.map_ids == m].mean())
