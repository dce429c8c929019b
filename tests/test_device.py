"""trainer.device: auto, cpu, cuda, cuda:N. Every tensor of a run lives on the chosen device and
checkpoints load across devices. The CUDA tests run only where torch sees a GPU."""
import pytest
import torch

import crowd_pinn.tracking.store  # noqa: F401  (registers the ${cwd:} resolver)
from helpers import small_problem
from crowd_pinn.training import checkpoint as ckpt
from crowd_pinn.core.errors import ConfigError
from crowd_pinn.core.runtime import resolve_device
from crowd_pinn.training.loop import fit

CUDA = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA GPU")


def _devices(problem) -> set:
    tensors = list(problem.parameters()) + list(problem.buffers()) + [problem.X_col, *problem.X_bc.values()]
    return {t.device.type for t in tensors if t is not None}


def test_auto_is_the_gpu_where_there_is_one_else_the_cpu():
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    assert resolve_device(None) == resolve_device("auto") and resolve_device("CPU") == torch.device("cpu")


@pytest.mark.parametrize("name,match", [("gpu", "is not a device; use auto, cpu, cuda or cuda:N"),
                                        ("cuda:x", "is not a device"), ("cuda:99", "CUDA")])
def test_a_device_that_is_not_there_is_one_sentence(name, match):
    if name == "cuda:99" and not torch.cuda.is_available():
        match = "torch sees no CUDA GPU here"
    with pytest.raises(ConfigError, match=match):
        resolve_device(name)


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a GPU")
def test_cuda_without_a_gpu_is_refused_not_replaced():
    with pytest.raises(ConfigError, match="trainer.device=cuda: torch sees no CUDA GPU here"):
        small_problem("cuda")


@pytest.mark.parametrize("optimizer", ["adam", "kfac"])
def test_a_cpu_run_keeps_everything_on_the_cpu(optimizer):
    problem, stages = small_problem("cpu", optimizer)
    fit(problem, stages, 3, log_every=1, progress=False)
    assert _devices(problem) == {"cpu"}


@CUDA
@pytest.mark.parametrize("optimizer", ["adam", "natgrad", "kfac", "ekfac"])
def test_a_cuda_run_trains_there_and_resumes_on_the_cpu(optimizer, tmp_path):
    problem, stages = small_problem("cuda", optimizer)
    path = tmp_path / "checkpoint.pt"
    fit(problem, stages, 6, log_every=1, progress=False, checkpoint=path, stop_after=3)
    assert _devices(problem) == {"cuda"}
    for device in ("cpu", "cuda"):
        other, other_stages = small_problem(device, optimizer)
        start = ckpt.restore(other, other_stages, ckpt.load(path))
        fit(other, other_stages, 6, log_every=1, progress=False, start=start)
        assert _devices(other) == {device.split(":")[0]}


@pytest.mark.parametrize("env,expected", [({}, "PASSIVE"), ({"GOMP_SPINCOUNT": "50"}, "None"),
                                          ({"OMP_WAIT_POLICY": "ACTIVE"}, "ACTIVE"),
                                          ({"CROWD_PINN_KEEP_OMP_DEFAULT": "1"}, "None")])
def test_importing_crowd_pinn_makes_idle_threads_wait_passively_unless_told_otherwise(env, expected):
    import os
    import subprocess
    import sys

    base = {k: v for k, v in os.environ.items()
            if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT", "CROWD_PINN_KEEP_OMP_DEFAULT")}
    out = subprocess.run([sys.executable, "-c", "import os, crowd_pinn; print(os.environ.get('OMP_WAIT_POLICY'))"],
                         env={**base, **env}, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == expected


def test_default_threads_leave_the_cores_other_processes_hold():
    import os

    from crowd_pinn.core.runtime import busy_cores, default_threads

    cores = os.cpu_count() or 1
    alone = max(1, min(2, cores))
    assert default_threads() == alone and default_threads(busy=0.2) == alone
    assert default_threads(busy=float(cores)) == 1 and default_threads("JoblibLauncher", busy=0.0) == 1
    if cores == 2:
        assert default_threads(busy=0.9) == 1
    busy = busy_cores(0.05)
    assert busy is None or 0.0 <= busy <= cores + 1e-9


def test_a_diagnosis_evaluates_its_state_on_the_network_device_and_makes_nothing_elsewhere():
    """The default device set to 'meta' for the evaluation: a tensor made without the fit's device
    (the evaluation points, the parameter values of the residual) lands on 'meta', and mixing it with
    the network's (CPU) tensors fails; passed through everywhere, the state comes back on the CPU."""
    import numpy as np

    from crowd_pinn.diagnosis import attribution as A

    problem, _ = small_problem("cpu")
    points = np.random.default_rng(0).uniform([0.5, 0.5, 0.1], [9.5, 4.5, 0.9], (64, 3))
    torch.set_default_device("meta")
    try:
        state = A.evaluate_state(problem.net, points, chunk=32)
        f = A.residual(problem.model, state, problem.values())
    finally:
        torch.set_default_device(None)
    assert {state.X.device.type, state.u.device.type, state.du.device.type, state.lap.device.type} == {"cpu"}
    assert state.u.dtype == torch.float64 and state.u.shape == (64, 3)
    assert {v.device.type for v in f.values()} == {"cpu"} and all(torch.isfinite(v).all() for v in f.values())
