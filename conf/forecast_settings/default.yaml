# @package forecast
# The forecast's settings (crowd-pinn-forecast, and the simulation fitter of crowd-pinn-diagnose's loop
# on measured data): written once, composed by conf/forecast.yaml and conf/diagnose.yaml.
heldout_share: 0.25          # the last quarter of the window is forecast
exit: measured               # measured (the exit sensor's state) | free (zero gradient)
far_from_ends_m: 2.0         # tables also score the cells at least this far (or the boundary data's reach)
                             # from every open side: the forecast there is not fed by the sensors
min_gain: 0.05               # a ladder step is kept when it lowers the calibration cost by 5 %
calibration:
  horizon: 16                # slices per shooting window (4 s at 0.25 s slices)
  every: 16                  # a window starts every 16 slices
  max_evaluations: 40        # residual evaluations at most (each accepted step adds one Jacobian pass)
  jacobian: exact            # exact: one forward-mode pass through the solver for all free parameters
                             # (solver/tangents.py) | 2-point: forward differences, a step of 5 % in log
  ftol: 1.0e-6               # converged: the cost changed by less than this share of itself
  gtol: 1.0e-8               #   or the projected gradient fell below this
start: {alpha: 2.0, c: 0.354, v_max: 1.34, rho_jam: 0.771, kappa: 0.05, exit_capacity: 1.5, wall_drop: 0.1,
        wall_width: 0.3}   # rho_jam: 5.4 / 7.0
models:                      # the ladder, in order: each step adds one piece to the one before
  bellomo_dogbe: {free: [alpha, c]}                                  # (exit_capacity and wall_slowdown
  fundamental_diagram: {free: [alpha, c, v_max, rho_jam]}            #  each add theirs to pressure)
  pressure: {effects: [pressure], free: [alpha, c, v_max, rho_jam, kappa]}
  exit_capacity: {effects: [pressure], free: [alpha, c, v_max, rho_jam, kappa, exit_capacity]}
  wall_slowdown: {effects: [pressure, wall_slowdown], free: [alpha, c, v_max, rho_jam, kappa, wall_drop, wall_width]}
trace:                       # trace the chosen model's calibration residual to the effects it lacks
  enabled: false             # (forecast/trace.py): a score test per library effect, the best refitted
  candidates: null           # null: every library effect the chosen model lacks
  refits: 2                  # how many of the best-scored candidates are refitted with their strength free
bootstrap: 8                 # block-bootstrap replicates for the chosen model's 90 % intervals (0: none)
pinn_run: null               # a crowd-pinn-train run dir on the same data that held out the forecast
                             # window (data.heldout_window): adds the PINN's extrapolation row
threads: 1                   # torch threads per process
device: auto                 # where the solver runs: auto (a CUDA GPU where torch sees one, else cpu), cpu,
                             # cuda or cuda:N; float64 on both
workers: 2                   # processes for the fits that do not wait on each other (the ladder steps'
                             # configured-start fits beside the chain of warm starts, the bootstrap
                             # replicates): this one and workers - 1 others (forecast/workers.py); 1 runs them in turn
