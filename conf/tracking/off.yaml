enabled: false
uri: sqlite:///runs/mlflow.db
artifact_root: runs/mlartifacts
experiment: dvlprob
run_name: null
