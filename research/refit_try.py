import sys, time
import numpy as np
from plumetrace.evaluation.runner import make_suite_policy, run_suite
from plumetrace.evaluation.suite import make_suite
from plumetrace.policies.bayes import BayesConfig
from plumetrace.scenarios import GeneratorConfig, generate

wind, seed, eps, every = float(sys.argv[1]), int(sys.argv[2]), sys.argv[3], int(sys.argv[4])
dataset = generate(GeneratorConfig(n_sources=1, max_sources=4, seed=seed, wind_direction=wind))
suite = make_suite(dataset, n_episodes=10000, n_agents=2, max_steps=1000, seed=1, task="declare")
keep = np.array([int(e) for e in eps.split(",")]) if "," in eps else slice(0, int(eps))
chunk = suite.select(keep)
t = time.process_time()
pol = make_suite_policy("bayes", chunk, dataset, config=BayesConfig(stop_risk=0.003, refit_every=every))
res = run_suite(pol, chunk, dataset, progress=False, workers=1, name="x")
cpu = time.process_time() - t
print("every", every, "success", res.success.astype(int).tolist() if len(res.success) < 20 else res.success.mean(),
      "declared", res.declared.mean(), "steps", res.steps.tolist() if len(res.steps) < 20 else res.steps.mean(), f"cpu {cpu:.1f}s")
found_all = res.found >= np.asarray(chunk.n_sources if hasattr(chunk, "n_sources") else res.found)
print("premature", (res.declared & ~res.success).mean(), "undeclared", (~res.declared).mean(), "steps_mean", res.steps.mean())
