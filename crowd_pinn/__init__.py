"""crowd_pinn: identify the parameters of macroscopic crowd models with physics-informed neural
networks and a finite-volume solver.

Importing the package makes torch's idle OpenMP threads wait passively (OMP_WAIT_POLICY=PASSIVE),
unless the environment already sets a wait policy or GNU OpenMP's spin count. By default an idle
thread spins (libgomp: about 300,000 times) before it sleeps; a thread whose partner waits for a
core that another process holds burns its own core meanwhile, and a 2-thread step beside one busy
process became 7.4x slower; passive, 1.6x, and alone within 3 % of the spinning step
(benchmarks/sharing_cores.py, docs/performance.md). It takes effect where torch is imported after
crowd_pinn, as every command does. CROWD_PINN_KEEP_OMP_DEFAULT=1 leaves the OpenMP runtime's
default alone.
"""
import os as _os

if not ({"OMP_WAIT_POLICY", "GOMP_SPINCOUNT"} & set(_os.environ)) and not _os.environ.get("CROWD_PINN_KEEP_OMP_DEFAULT"):
    _os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
