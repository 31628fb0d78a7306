"""Live play: a person plays Overcooked in the browser with an agent, in real time (``dizco play``).

``session`` holds one game and the agent's non-blocking seat, ``server`` the aiohttp app that ticks
each game at a fixed rate, ``recording`` saves games in the human-data format, ``partners`` loads
the agent by name, ``cli`` is the command, ``static/`` the page (plain JS on a canvas, no build).
"""
