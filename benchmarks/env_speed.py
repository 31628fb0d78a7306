"""Environment speed: our engine against the reference package, in one run.

    python -m benchmarks.env_speed [--layout counter_circuit] [--seconds 3] [--num-envs 1024]

Measures, with uniform random joint actions:
- reference transition (``overcooked`` 0.2.1 ``get_state_transition``), transition plus the
  lossless encoding of both players (the least a step with observations has to do), and the
  reference's own env class ``overcooked.env.Overcooked`` (observations, rewards, infos);
- our single PettingZoo env step (observations, rewards, events, infos) and our bare engine
  step with a batch of one;
- our batched engine at ``--num-envs`` kitchens, dynamics only and with lossless observations.
Prints steps per second and the ratios; ``--json PATH`` writes them.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from dizco_envs import overcooked_v0
from dizco_envs.overcooked import EngineState, load_layout, step


def _rate(fn, seconds: float, steps_per_call: int = 1) -> float:
    fn()   # warm up caches and lazily built tables
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        fn()
        n += 1
    return n * steps_per_call / (time.perf_counter() - start)


def _reference_rates(layout_name: str, seconds: float, joints: list) -> dict[str, float]:
    try:
        from overcooked.mdp.actions import Action
        from overcooked.mdp.overcooked_mdp import OvercookedGridworld
    except ImportError:
        return {}
    layout = load_layout(layout_name)
    mdp = OvercookedGridworld.from_grid(list(layout.grid), base_layout_params={
        "old_dynamics": True,
        "start_all_orders": [{"ingredients": ["onion"] * a + ["tomato"] * b} for a, b in layout.orders]})
    holder = {"s": mdp.get_standard_start_state(), "k": 0}
    ref_joints = [tuple(Action.INDEX_TO_ACTION[a] for a in j) for j in joints]

    def transition(encode: bool):
        def run():
            joint = ref_joints[holder["k"] % len(ref_joints)]
            holder["k"] += 1
            s, _ = mdp.get_state_transition(holder["s"], joint)
            holder["s"] = s if s.timestep < 400 else mdp.get_standard_start_state()
            if encode:
                mdp.lossless_state_encoding(s)
        return run

    rates = {"reference_transition": _rate(transition(False), seconds),
             "reference_transition_lossless": _rate(transition(True), seconds)}
    # The reference's own single-agent-team env (observations for both players, rewards, infos).
    from overcooked.env import Overcooked
    from overcooked.mdp.overcooked_env import OvercookedEnv
    env = Overcooked(OvercookedEnv.from_mdp(mdp, horizon=400, info_level=0))
    env.reset()
    arrays = [np.array(j) for j in joints]

    def env_step():
        step = env.step(arrays[holder["k"] % len(arrays)])
        holder["k"] += 1
        if step.done:
            env.reset()
    rates["reference_env_step"] = _rate(env_step, seconds)
    return rates


def measure(layout_name: str, seconds: float, num_envs: int, seed: int = 0) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    # The same pre-drawn joint actions drive every single-env measurement, so no one pays for the RNG.
    joints = [tuple(int(a) for a in j) for j in rng.integers(6, size=(4096, 2))]
    rates = _reference_rates(layout_name, seconds, joints)

    env = overcooked_v0.parallel_env(layout=layout_name)
    env.reset(seed=seed)
    dicts = [{"player_0": a, "player_1": b} for a, b in joints]
    k = {"i": 0}

    def pz_step():
        env.step(dicts[k["i"] % len(dicts)])
        k["i"] += 1
        if not env.agents:
            env.reset()
    rates["ours_pettingzoo_step"] = _rate(pz_step, seconds)

    layout = load_layout(layout_name)
    single = EngineState.initial(layout)
    arrays = [np.array([j], np.int64) for j in joints]

    def engine_step():
        step(layout, single, arrays[k["i"] % len(arrays)])
        k["i"] += 1
    rates["ours_engine_batch1"] = _rate(engine_step, seconds)

    vec = overcooked_v0.vector_env(num_envs, layout=layout_name)
    vec.encode_obs = False
    vec.reset(seed=seed)
    actions = rng.integers(6, size=(64, num_envs, 2))
    i = {"k": 0}

    def vec_step():
        vec.step(actions[i["k"] % 64])
        i["k"] += 1
    rates["ours_batched_dynamics"] = _rate(vec_step, seconds, num_envs)
    vec.encode_obs = True
    rates["ours_batched_lossless"] = _rate(vec_step, seconds, num_envs)
    return rates


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--layout", default="counter_circuit")
    parser.add_argument("--seconds", type=float, default=3.0, help="time per measurement")
    parser.add_argument("--num-envs", type=int, default=1024)
    parser.add_argument("--json", help="write the rates to this file")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    rates = measure(args.layout, args.seconds, args.num_envs)
    print(f"layout {args.layout}, {args.seconds:g} s per measurement, random joint actions")
    for name, r in rates.items():
        print(f"  {name:32s} {r:14,.0f} steps/s")
    ratios = {}
    if "reference_transition" in rates:
        ratios["pettingzoo_vs_reference_env_step"] = rates["ours_pettingzoo_step"] / rates["reference_env_step"]
        ratios["pettingzoo_vs_reference_with_obs"] = (rates["ours_pettingzoo_step"]
                                                      / rates["reference_transition_lossless"])
        ratios["engine_batch1_vs_reference_transition"] = rates["ours_engine_batch1"] / rates["reference_transition"]
        ratios["batched_dynamics_vs_reference_transition"] = (rates["ours_batched_dynamics"]
                                                              / rates["reference_transition"])
        ratios["batched_lossless_vs_reference_with_obs"] = (rates["ours_batched_lossless"]
                                                            / rates["reference_transition_lossless"])
        for name, r in ratios.items():
            print(f"  {name:42s} {r:8.1f}x")
    else:
        print("  (the reference package `overcooked` is not installed: pip install '.[dev]')")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"layout": args.layout, "num_envs": args.num_envs, "rates": rates, "ratios": ratios}, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
