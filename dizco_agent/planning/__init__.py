"""Planning with the models: reward on imagined states, inverse dynamics, search, partner inference."""
