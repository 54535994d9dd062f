# Root config. Schema: dvlprob.config.root.Config. One conf group per swappable part.
defaults:
  - schema
  - dvl: janus
  - data: sim       # after dvl: a log folder's data=log sets the DVL's geometry and installation
  - ekf: default
  - nav: default
  - imu: navigation_grade
  - estimator: ls
  - error_model: white
  - tracking: mlflow
  - _self_

seed: 0
cache_dir: runs/cache
progress: true
figures: true

hydra:
  run:
    dir: runs/outputs/${now:%Y-%m-%d_%H-%M-%S}_${estimator.name}
  sweep:
    dir: runs/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  job_logging:      # the log on stderr (and in the run folder's app.log), the results on stdout
    handlers:
      console:
        stream: ext://sys.stderr
  callbacks:
    mlflow_sweep:
      _target_: dvlprob.sweep.SweepCallback
