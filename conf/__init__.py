"""crowd_pinn's Hydra configs, shipped as the package ``crowd_pinn.conf`` (see pyproject.toml)."""
