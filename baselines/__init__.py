"""Partners and baselines: scripted players, the BC human proxy and SB3-PPO populations."""
