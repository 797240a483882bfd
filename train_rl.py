"""Train a terrain-adaptive policy on a QuadImpact env: the main job.

    python train_rl.py            # PPO, mixed course, estimated impact channel
    python train_rl.py --help     # every option, with its default

The same as ``quadimpact-train``; the options and the work are in ``agents.train_cli``.
"""

from agents.train_cli import main

if __name__ == "__main__":
    main()
