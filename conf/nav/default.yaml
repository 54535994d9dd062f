# The navigator fed one sample at a time (dvlprob.nav.navigator). Schema: dvlprob.config.nav.NavConfig.
max_delay_s: 0.0       # samples up to this late [s] are put back in stamp order; later ones dropped
smoother_lag_s: null   # with ekf.smoother=rts: a fixed-lag smoother of this lag [s]; null: the whole mission
