"""What every room shares and that knows nothing of crowds: the error types (one sentence, no
traceback), the name-keyed registry, typed config checks, threads and devices, the OmegaConf
resolvers and the rule that a command writes only directories it owns."""
from crowd_pinn.core.config_checks import (integer, positive_int, non_negative_int, number, positive_float,
                                           fraction, check_arguments)
from crowd_pinn.core.errors import ConfigError, CrowdPinnError, DataError, run_cli
from crowd_pinn.core.owned_dir import (MANIFEST, OwnedDir, check_writable, claim_run_dir, owned_files,
                                       write_manifest)
from crowd_pinn.core.registry import Registry
from crowd_pinn.core.resolvers import register_resolvers
from crowd_pinn.core.runtime import busy_cores, configure, default_threads, resolve_device, tune_allocator

__all__ = ["ConfigError", "CrowdPinnError", "DataError", "MANIFEST", "OwnedDir", "Registry", "busy_cores",
           "check_arguments", "check_writable", "claim_run_dir", "configure", "default_threads", "fraction",
           "integer", "non_negative_int", "number", "owned_files", "positive_float", "positive_int",
           "register_resolvers", "resolve_device", "run_cli", "tune_allocator", "write_manifest"]
