"""``python -m studies.arms``: the arms study's command (``studies.arms.run.main``)."""

from studies.arms.run import main

if __name__ == "__main__":  # (a spawned worker imports this module too)
    main()
