# An external data-set directory: observations.csv + scenario.yaml (see README).
kind: dataset
path: null
n_observations: null      # null: use all observations
heldout_fraction: 0.1     # share held out when the directory has no heldout.csv
heldout_window: null       # [ta, tb]: hold out every observation in this time window instead (a forecast)
initial_window: 0.02      # without initial.csv: observations within this share of the horizon after t0
