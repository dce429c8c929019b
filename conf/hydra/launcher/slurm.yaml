# A Slurm cluster through Hydra's submitit plugin: crowd-pinn-train -m hydra/launcher=slurm
#   hydra.launcher.partition=NAME experiment=architecture trainer.seed=0,1,2
# Point tracking.uri at an MLflow tracking server the nodes can reach (README, "Beyond one
# machine"); never put the SQLite store on NFS.
defaults:
  - submitit_slurm

partition: null            # your partition, e.g. hydra.launcher.partition=cpu
timeout_min: 120           # wall-clock limit per job
cpus_per_task: 2           # one job = one run; trainer.threads follows (null: up to 2)
gpus_per_node: 0           # the reference network runs on CPUs
tasks_per_node: 1
mem_gb: 8
nodes: 1
array_parallelism: 64      # at most this many jobs at once
# the time limit: SLURM warns a job with SIGUSR2 signal_delay_s before it; the job checkpoints, ends its
# MLflow run KILLED, and submitit requeues it (at most max_num_timeout times); the requeued job finds
# its checkpoint in its own folder and continues (SLURM_RESTART_COUNT >= 1)
signal_delay_s: 120
max_num_timeout: 3
