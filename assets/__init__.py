"""Robot description files (URDF), installed as the ``quadenv.assets`` package."""
