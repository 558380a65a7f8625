"""prism-rl's Hydra configs: this folder ships in the wheel as the package ``prism_rl.conf`` (pyproject.toml)."""
