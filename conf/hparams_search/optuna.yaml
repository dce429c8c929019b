# @package _global_
# Hyper-parameter search with Hydra's Optuna sweeper (pip install -e ".[optuna]"): minimizes what
# crowd-pinn-train returns: optimized_metric.
#   crowd-pinn-train -m hparams_search=optuna [hydra.sweeper.n_trials=40]
defaults:
  - override /hydra/sweeper: optuna

optimized_metric: rel_error_sum   # on measured data (no truth): optimized_metric=heldout_rmse_sum

hydra:
  sweeper:
    direction: minimize
    study_name: crowd_pinn_adam
    n_trials: 20
    n_jobs: 1
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: 0
    params:
      optimizer.lr: tag(log, interval(3e-4, 1e-2))
      optimizer.param_lr: tag(log, interval(3e-3, 1e-1))
      model.width: choice(32, 64, 96)
      sampler.n_collocation: choice(512, 1024, 2048)
