# The estimator's R_k as it is: its errors are taken as white. Schema: dvlprob.config.ErrorModelConfig.
name: white
folds: 3
