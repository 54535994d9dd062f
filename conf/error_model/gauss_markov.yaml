# R_k inflated by (1 + phi) / (1 - phi) per axis, phi of a first-order Gauss-Markov error fitted to
# the errors on held-out training trajectories (folds-fold cross-validation). dvlprob.estimators.gauss_markov
name: gauss_markov
folds: 3
