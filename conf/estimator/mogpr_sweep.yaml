# MOGPR as in mogpr.yaml, trained on every 2nd training ping (n = 2200), for the experiments that
# train many models (calibration, scenarios, kernel ablation) so that each runs in minutes on the
# 2-core machine: a fit costs ~n^3. The paper sweep trains on all pings (n = 4400).
defaults:
  - mogpr
subsample: 2
