iterations: 15000
seed: 0
log_every: 100
threads: null        # null: 1 per job under hydra/launcher=joblib, else up to 2
device: auto         # auto (a CUDA GPU where torch sees one, else cpu), cpu, cuda or cuda:N
dtype: float32
progress: true
figures: true        # each fit's figures (convergence, diagram, initial density) beside it and in MLflow; false: its numbers
                     # and history only (sweeps and diagnoses of many small fits: matplotlib costs seconds a fit)
checkpoint_every: 500  # write <run dir>/checkpoint.pt every N iterations (0: only on SIGINT/SIGTERM)
resume: null           # a checkpoint.pt to continue from, with the run's own config
max_wall_s: null       # end the fit (with a checkpoint) after this many wall seconds; null: run all iterations
allocator: tuned       # tuned: glibc keeps freed blocks (crowd_pinn/core/runtime.py); default: leave malloc alone
