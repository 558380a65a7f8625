"""prism-rl: PRISM social robot navigation as a TorchRL extension.

Subpackages: ``sim`` (numpy/PyBullet/ORCA simulator, no torch), ``envs`` (TorchRL env),
``transforms`` (PRISM TensorDict transforms), ``models``, ``objectives``, ``data``, ``train``, ``eval``.
Keys of the public TensorDict contract live in :mod:`prism_rl.keys`.
"""

__version__ = "0.1.0"
