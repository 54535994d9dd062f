# Least squares, eq. (eqn:99); constant R = r_std^2 I (manufacturer figure, paper Fig. mes_cov).
defaults:
  - schema_ls
name: ls
r_std: 0.02
