"""Issue 11, ninth session (experiment, reverted): the eighth session's lattice_shapes.py with
BayesConfig overrides (KEY=VALUE after the output file). Run from runs/b11:
    python lattice_shapes.py SUITE face:2 OUT.json n_candidates=24
    python lattice_shapes.py SUITE face:2 OUT.json   # every 2nd cell of the downwind face(s)
    python lattice_shapes.py SUITE face:1 OUT.json   # the whole face
    python lattice_shapes.py SUITE none:1 OUT.json   # no lattice (the baseline)
"""
import sys, json, numpy as np
from plumetrace.evaluation.runner import run_suite, suite_task
from plumetrace.evaluation.suite import load_suite
from plumetrace.memory import tune_for_batches
from plumetrace.policies.bayesian import BayesPolicy, BayesConfig
from plumetrace.scenarios import default_dataset, load
tune_for_batches()
suite_path, variant, out = sys.argv[1], sys.argv[2], sys.argv[3]
import ast, dataclasses
over = dict(kv.split('=') for kv in sys.argv[4:])
suite = load_suite(suite_path)
label = None if suite.dataset_label == "default" else suite.dataset_label
ds = load(label) if label else default_dataset()
pol = BayesPolicy(suite_task(suite, ds), None, sensor=suite.sensor, config=BayesConfig(**{k: ast.literal_eval(v) for k, v in over.items()}))
c = pol.lattice.coords
n = np.asarray(ds.grid.shape) - 1
th = np.deg2rad(suite_task(suite, ds).wind_direction)
w = np.array([np.cos(th), np.sin(th), 0.0])
down = np.zeros(len(c), bool)
for ax in range(2):
    if w[ax] > 1e-6: down |= c[:, ax] == n[ax]
    if w[ax] < -1e-6: down |= c[:, ax] == 0
kind, s = variant.split(':'); s = int(s)
on = ((c % s) == (n % s)).all(1) if kind == 'grid' else None
if kind == 'face':
    sel = down & ((c % s) == (n % s)).sum(1) >= 2  # stride along the face's two axes (the face axis is fixed)
    sel = down & np.array([all(((c[i, a] - n[a]) % s == 0) for a in range(3) if not (c[i,a] in (0, n[a]) and (w[a] != 0))) for i in range(len(c))])
elif kind == 'none':
    sel = np.zeros(len(c), bool)
elif kind == 'grid':
    sel = on
pol._lattice = c[sel] if sel.any() else None
print(variant, 'lattice cells', 0 if pol._lattice is None else len(pol._lattice))
res = run_suite(pol, suite, ds, batch_size=150, progress=False, workers=2)
json.dump({'per_episode': {'steps': res.steps.tolist(), 'success': res.success.tolist(), 'map_ids': res.map_ids.tolist()}}, open(out, 'w'))
print(variant, res.steps.mean(), res.success.mean(), res.wall_s)
