# The reference scenario: a 20 m x 10 m corridor, walls at y = 0 and y = 10, open ends.
# Two density ridges, dense upstream and thinning downstream (monotone in x, so the flow along x is
# expansive and stays resolved), a lateral velocity mode that decays at rate alpha, and an initial
# velocity at half the equilibrium speed, so both alpha (relaxation) and c (rho up to 0.51) act.
# Generated on first use with the finite-volume solver and cached under data.cache_dir.
kind: synthetic
name: corridor
domain: {x: [0.0, 20.0], y: [0.0, 10.0], t: [0.0, 3.0]}
v_max: 1.4
v0: [1.0, 0.0]
boundaries: {x_min: open, x_max: open, y_min: wall, y_max: wall}
truth: {alpha: 2.0, c: 1.5}
initial:
  background: 0.08
  ridges:
    - {amplitude: 0.45, y: 2.5, sigma_y: 1.8, x_front: 7.0, width: 2.5}
    - {amplitude: 0.40, y: 7.5, sigma_y: 1.6, x_front: 10.0, width: 2.5}
  velocity_fraction: 0.5
  vy_amplitude: 0.3
grid: [200, 100]          # the data grid; the refinement check also runs at 2x
refinement_check: true
refinement_tol: 2.0e-3    # RMS difference of rho, vx, vy between the two grids
viscosity: 0.0            # declared regularization mu lap(v): a model change, off
effects: []               # effects in the data-generating model (crowd_pinn.model.EFFECTS), parameters in truth
slow_zones: []            # simulator-only slow-down zones, an effect outside the library (simulate.slow_zones)
unmodelled: []            # simulator-only timed_slow_zone / source / sink entries, outside the library (data/unmodelled.py)
snapshot_dt: 0.01        # snapshot spacing; observations are interpolated linearly in time between snapshots
n_observations: 10000
n_heldout: 2000
n_initial: 2000
seed: 0
heldout_fraction: 0.1     # used only when a data set has no heldout.csv
heldout_window: null       # [ta, tb]: hold out every observation in this time window instead (a forecast)
cache_dir: null           # null: $CROWD_PINN_CACHE or ~/.cache/crowd_pinn
