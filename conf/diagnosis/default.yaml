# crowd-pinn-diagnose: find the residual the declared model leaves and trace it to an effect.
# See crowd_pinn/diagnosis/pipeline.py and attribution.py for the method and docs/diagnosis.md for the study.
# The fits use natgrad (float64, the fastest accurate optimizer of docs/performance.md, and it fits
# every effect of the library); diagnosis=adam is the earlier configuration (Adam, 15,000 iterations a fit).
defaults:
  - selector: score     # conf/diagnosis/selector/: score (a stated false-alarm rate) | stepwise (fixed floor multiples)
  - override /optimizer@_global_.optimizer: natgrad
name: default
fitter: auto            # which fitter runs the loop: pinn (the PINN's fitted state, scattered data) | simulation
                        # (calibration by simulation, crowd_pinn/forecast/loop_fitter.py: measured fields on a grid,
                        # with forecast.* settings) | auto: simulation for data=hermes_corridor and for a data set of
                        # gridded fields (crowd-pinn-convert), pinn otherwise
simulation:             # the loop with the simulation fitter (crowd_pinn/diagnosis/loop.py); it keeps an effect by
                        # diagnosis.refit_z on its validation forecast and stops after selector.max_effects
  base: fundamental_diagram  # the base model: one of forecast.models
  candidates: null      # null: every library effect and exit_capacity
  refits: 2             # each round refits this many of the best-scored candidates (exit_capacity is always refitted)
  validation_share: 0.25  # the last share of the calibration window the loop judges its fits on (the forecast
                        # window stays unseen)
  block_s: 1.0          # s: the validation forecast's time blocks for the refit test's block bootstrap
  min_gain: 0.02        # a kept trial lowers the validation error by at least this share of it (beyond the test's
                        # standard errors): two nearly equal forecasts differ almost deterministically, so an effect
                        # that changes nothing could otherwise win
fit:                    # where the configured optimizer is fit.optimizer: its settings and each fit's
  optimizer: natgrad    # iterations (another optimizer keeps its own: diagnosis/pipeline.py fit_config)
  settings: {rows: 512, damping_decay: 0.95, scale_physical: true}  # these replace optimizer.*: set them here;
                        # scale_physical: Marquardt's scaling of the physical parameters' damping, which brings
                        # small effects much closer (docs/diagnosis.md); natgrad's max_log_step (0.5) guards it
  base: 150
  twin: 150             # each null twin and injected twin, fitted as the base fit was (a fresh network, its budget)
  augmented: 450        # warm-started from the base fit (warm_start); 300 left density relaxation's alpha
                        # 0.38 % off with the scaling, still converging (docs/diagnosis.md)
  bias_twin: 100        # warm-started from the refit (bias_correction below); its values move in the first iterations
candidates: [pressure, gradient_avoidance, viscosity, density_relaxation, anticipation]
pde_weight: 0.1         # every fit of a diagnosis weights the PDE term by this times loss.weights.pde:
                        # the state follows the data, and the residual shows what the model lacks
n_eval: 8192            # scrambled-Sobol points where the residuals are evaluated
twins: 4                # null twins: independent noise draws of the declared model's simulation, each fitted as
                        # the data were (own seed); the first sets the noise floor, all are the score test's null
                        # draws (its t has twins - 1 degrees of freedom: 4 gives t_3)
detection:              # detection limits in every report (crowd_pinn/diagnosis/detection.py); null: none
  power: 0.8            # the limit is the magnitude the score test selects with this probability
  inject:               # the magnitude injected into a twin to measure each effect's score gain: a third of the
    pressure: 0.1       # magnitudes of docs/diagnosis.md's study (kappa 0.3, beta 1, mu 0.5, eta 1, ell 1)
    gradient_avoidance: 0.33
    viscosity: 0.17
    density_relaxation: 0.33
    anticipation: 0.33
warm_start: true        # the augmented fit starts from the base fit's network
reuse: true             # a fit whose run directory holds net.pt and result.json of the same data and
                        # fit config (a hash of both, in net.pt) is loaded, not redone
twin:
  warm_start: false     # the twins start from fresh networks, as the base fit did: a twin warm-started from the base
                        # fit is fitted for longer than the data were, its reconstruction error smaller, and the
                        # score test would read that difference as an effect
  initial: observed     # the twins' state at t0: observed = the data's initial rows (initial.csv) through a smoothing
                        # spline at their own noise (diagnosis/twin.py), the twins observed at t0 where those rows
                        # are, with that noise; falling back to fitted where the data have fewer than 50 rows;
                        # fitted = the base fit's state at t0, observed on ~2,000 cells. Why observed: twins started from the
                        # network's own state are fitted closer and alike (on the study's null corridor their pressure
                        # scores spread 0.008 about -0.038, against the data's +0.084: t 13, a false alarm); from the
                        # observed rows they spread 0.058 and the data's score sits among them (t 1.1)
  cell: 0.1             # m: the twin's solver cell size
  snapshot_dt: 0.02     # s: the twin's snapshot spacing (observations interpolate linearly in time)
map_times: 3            # x-y residual maps at this many interior times
region_share: 0.5       # the unexplained region holds this share of the excess residual energy
unexplained_warn: 0.3   # the report says the model still lacks an effect above this unexplained fraction
refit_z: 2.0            # the refit is kept when its held-out error is lower by this many standard errors
                        # (paired over held-out points) and its values are plausible (refit_test.py)
refit_max_unexplained: 0.9  # ... and its own residual leaves at most this share of the base residual's excess
                        # (a refit that explains nothing but predicts a little better absorbed an effect
                        # outside the library: mild_zone_forced, docs/diagnosis.md)
refit_seeds: 1          # ... and lower by more than it moves between base fits from this many other seeds
                        # (fresh networks, the base fit's budget; the mean move, as a share of the base fit's error,
                        # applied at the control's: refit_test.py; run only for a refit that passes the rest; 0: off)
bias_correction: true   # after a kept refit, fit the augmented model's own twin as the refit was fitted and
                        # report each value less the bias the fit shows there (a parametric bootstrap:
                        # pipeline.py fit_bias_twin; docs/diagnosis.md)
workers: 2              # processes running fits at once, within the diagnosis's torch threads (trainer.threads,
                        # or up to 2), split evenly while they do: at 2 threads, the control beside the refit and
                        # the seed fits beside the base fit, one thread each, the bias twin then at two
                        # (diagnosis/fits.py, docs/diagnosis.md); 1: one fit after another
floor_excess: 1.0       # a base residual less than this many noise floors above the twin's counts as at the floor
                        # (a fit's residual energy varies by tens of per cent between seeds)
