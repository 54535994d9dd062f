# MOGPR as in mogpr.yaml, trained on every 2nd training ping (n = 2200): the paper sweep trains
# six MOGPRs, and at n = 4400 the per_task bound alone (3 Cholesky + inverse per iteration,
# benchmarks/mogpr_train.py) is ~5 min per model on the 2-core machine, over the 15 min budget.
defaults:
  - mogpr
subsample: 2
