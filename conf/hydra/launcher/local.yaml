# The experiments' default launcher: joblib, one job per core of the 2-core, 24 GiB machine this
# project is sized for (an exact GP at n = 4400 needs ~3 GiB per job). Its parallelism lives here,
# not in conf/experiment/, so that every experiment runs on every launcher:
#   python -m dvlprob +experiment=paper hydra.launcher.n_jobs=8         # a bigger machine
#   python -m dvlprob +experiment=paper hydra/launcher=submitit_local   # separate processes (submitit)
#   python -m dvlprob +experiment=paper hydra/launcher=slurm hydra.launcher.partition=gpu
defaults:
  - joblib

n_jobs: 2
