"""RL agents on the quadenv environment (Stable-Baselines3); arrives with the RL issue."""
