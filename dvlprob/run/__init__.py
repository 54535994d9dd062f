"""A job of the app: ``job`` orchestrates (lock, skip a finished config, compute, record),
``store`` keeps models, labels and results by key, ``scores`` scores one test trajectory,
``outputs`` writes the run folder and logs it to MLflow."""
