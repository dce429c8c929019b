"""crowd_pinn: identify the parameters of macroscopic crowd models with physics-informed neural
networks and a finite-volume solver.

Importing the package sets torch's OpenMP threads to wait passively (OMP_WAIT_POLICY=PASSIVE),
unless the environment already chooses a policy: a waiting intra-op thread then yields its core at
once instead of spinning, so a run that shares the cores with other work (a study, a CI runner)
slows down in proportion instead of tenfold. It takes effect only where torch is imported after
crowd_pinn (every command does so); benchmarks/sharing_cores.py measures it, docs/performance.md
has the numbers. CROWD_PINN_KEEP_OMP_DEFAULT=1 leaves the OpenMP runtime's default alone.
"""
import os as _os

if "OMP_WAIT_POLICY" not in _os.environ and not _os.environ.get("CROWD_PINN_KEEP_OMP_DEFAULT"):
    _os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
