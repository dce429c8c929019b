# Where every command's Hydra job writes, written once (each command's defaults list takes it).
# A run folder is named by the launch time and a random token (${uid:}), so launches in the same
# second never share one; the command claims it with a lock before writing (core/owned_dir.py).
run:
  dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}-${uid:}
sweep:
  dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}-${uid:}
  subdir: ${hydra.job.num}_${folder:${hydra.job.override_dirname}}   # at most 120 characters
job:
  chdir: false
