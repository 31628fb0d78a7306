"""The DiZCo agent: diffusion world model, action proposer, search and the asynchronous runtime."""
