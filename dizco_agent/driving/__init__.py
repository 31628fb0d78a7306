"""DiZCo's driving domain (paper section 4.1, appendix A): expert data, trajectory world model, planner.

- ``dataset``: tree-search expert episodes on the two-vehicle merge, and their training windows;
- ``world_model``: an EDM denoiser over the ego's future 7-feature trajectory, conditioned on
  the composite state of one other vehicle at a time;
- ``planner``: composed guidance over the N - 1 other vehicles (eq. 5) and the inverse planner;
- ``train``: training, export and loading; ``ppo``: the SB3 PPO baseline trained on N = 2.
"""
