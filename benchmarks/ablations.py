"""The DiZCo ablations (paper section 6.2-6.3, Figs. 4-5): one subcommand each, JSON + PNG + table.

    python -m benchmarks.ablations search_budget --layout counter_circuit [--episodes 10]
                                   [--grid-candidates 1 2 5 10] [--grid-sims 1 2 5]      # Fig. 5a
    python -m benchmarks.ablations horizon       --layout L [--horizons 4 8 16 32]        # Fig. 5b
    python -m benchmarks.ablations proposer      --layout L [--proposers learned go_to_onion random proposer_only]
    python -m benchmarks.ablations world_model   --layout L [--windows 256] [--control-windows 64]   # Fig. 4b, 4c
    python -m benchmarks.ablations partner       --layout L [--modes unconditional infer oracle] [--train-partners ...]
    python -m benchmarks.ablations realtime      --layout L [--fps 6.7] [--episodes 3]
    python -m benchmarks.ablations search_rule   --layout L [--rules paper mean mean_warm grounded]
                                   [--world-models learned engine]

Every command uses the shipped models (``dizco_agent/checkpoints/<layout>/``) and exits naming
the training commands when they are missing; ``--untrained-tiny`` runs the whole path with tiny
freshly initialised models instead (smoke tests: the outputs say so in red). Common options:
``--seed`` (fixed, printed, in the JSON), ``--episodes`` (per seat: each cell pools the agent as
player_0 and as player_1, so n = 2 x episodes), ``--steps`` (episode length, 400), ``--json`` /
``--png`` (default ``benchmarks/results/ablation_<command>_<layout>.{json,png}``), ``--device``,
``--threads``, and the planner knobs ``--num-candidates`` (I), ``--sims`` (J), ``--plan-steps``
(H_plan), ``--reward-to-go``, ``--sampler-steps`` (defaults: PlannerConfig's, as in the ZSC
table's DiZCo rows) and ``--partner-mode unconditional|infer`` (default "infer", which needs the
training manifest; the ``partner`` command sweeps the modes itself). Evaluation partners (``--partners``) default to
the held-out ``human_proxy`` and ``scripted_human_like``; the search-budget grid and the real-time
run default to ``human_proxy`` alone. Every cell of every episode-playing command uses the same
seeds (agent: seed and seed + 2, partner: seed + 1 and seed + 3), so variants are compared on
common random numbers. No number is typed in anywhere: all come from the run.

JSON schema (every command): ``ablation`` (the subcommand), ``layout``, ``command`` (the exact
command line), ``seed``, ``episodes_per_seat``, ``episode_steps`` (null for world_model),
``models`` {``source``: "shipped" | "untrained-tiny", ``device``, ``world_model_params``,
``proposer_params``, ``note``, ``commands`` (shipped: each checkpoint's recorded command, so a
model put in a shipped one's place for an experiment shows)}, ``torch_threads``, ``wall_s``,
``png``, ``planner`` (the PlannerConfig as a dict; not for world_model), and per command:

- A cell (search_budget, horizon, proposer, partner): ``partner``, ``mean``, ``std``,
  ``episodes`` (both seats), ``returns`` (every episode), ``as_player_0`` / ``as_player_1``
  {``mean``, ``std``, ``episodes``}, ``seeds`` {``agent``, ``partner``, ``env``}, plus the knob.
- ``search_budget``: ``partners``, ``grid`` {``I``: [...], ``J``: [...]}, ``cells`` (knobs ``I``, ``J``).
- ``horizon``: ``partners``, ``horizons``, ``cells`` (knob ``plan_steps``).
- ``proposer``: ``partners``, ``proposers``, ``cells`` (knob ``proposer``: learned | go_to_onion |
  random | proposer_only; the first three with the same world model and search, the last alone).
- ``search_rule``: ``partners`` (training partners: the engine world model copies them),
  ``rules``, ``world_models``, ``variants`` (row labels), ``leave_partner_out`` (partner
  inference ran without the evaluation partner among its hypotheses), ``cells`` (knobs ``variant``,
  ``world_model``: learned | engine | null, ``rule``: paper | mean | mean_warm | grounded |
  grounded_mean | grounded_mean_warm | grounded_8 | grounded_16 | grounded_tiebreak |
  grounded_discount | grounded_pickups | grounded_value | grounded_value4 | grounded_vote | null; the null
  row is the proposer alone at the same H_plan).
- ``partner``: ``partners``, ``held_out_partners``, ``training_partners``, ``modes``,
  ``hypotheses`` (the manifest), ``cells`` (knobs ``mode``, ``partner_kind``: held_out | training,
  ``partner_id``); the oracle (true id) mode exists only for training partners.
- ``world_model``: ``data``, ``episodes_in_data``, ``partner_condition``, ``guidance``,
  ``sampler_steps``, ``accuracy`` {``steps`` [1..H], ``windows``, ``samples_per_window``,
  ``cells_per_frame``, ``state_match`` / ``mismatch_cells`` {``mean`` [H], ``std`` [H], ``n``},
  ``persistence`` {``state_match``, ``mismatch_cells``} (the copy-s_t baseline),
  ``ego_first_step_wrong`` {``when_moved``, ``when_still``, ``moved``, ``n``} (the ego's location
  after its first action: wrong rate where it moved / stayed)},
  ``controllability`` {``windows``, ``samples_per_action``, ``overall`` / ``true_first_action`` /
  ``replaced_first_action`` {``rate``, ``std``, ``exact_rate``, ``n``}, ``per_action`` [six of
  those with ``action``]}.
- ``realtime``: ``fps``, ``partners``, ``modes``, ``rows``: {``mode``: async | sync, ``partner``,
  ``fps``, ``runtime``, ``mean``, ``std``, ``episodes``, ``returns``, ``as_player_0``,
  ``as_player_1``, ``underruns`` / ``stale_dropped`` / ``plans`` / ``late_ticks`` /
  ``steps_per_s`` {``mean``, ``std``, ``episodes``} per episode, ``underrun_rate``,
  ``planner_errors``, ``latency_ms`` {``median``, ``p95``, ``n``}, ``tick_ms`` {same}, ``seeds``}.
"""
from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import torch

from dizco_envs.atomic_file import atomic_write_json

from . import ablation_play as play
from . import ablation_realtime as realtime
from . import ablation_world_model as world_model
from .ablation_common import TINY_NOTE, Models, header, load_models, output_paths


@dataclass(frozen=True)
class Command:
    help: str
    add: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace, Models], dict]
    markdown: Callable[[dict], str]
    plot: Callable[[dict, object], None]
    needs: tuple[str, ...] = ("world_model", "proposer")


COMMANDS: dict[str, Command] = {
    "search_budget": Command("team reward over a grid of I candidates x J simulations (Fig. 5a)",
                             play.add_search_budget, play.run_search_budget, play.markdown_search_budget,
                             play.plot_search_budget),
    "horizon": Command("team reward vs the planning horizon H_plan, per partner (Fig. 5b)", play.add_horizon,
                       play.run_horizon, play.markdown_horizon, play.plot_horizon),
    "proposer": Command("learned vs 'go to onion' vs random proposer in the search, and the proposer alone (Fig. 4a)",
                        play.add_proposer, play.run_proposer, play.markdown_proposer, play.plot_proposer),
    "world_model": Command("state-match rate over the horizon and action controllability (Fig. 4b, 4c)",
                           world_model.add_world_model, world_model.run_world_model,
                           world_model.markdown_world_model, world_model.plot_world_model, ("world_model",)),
    "partner": Command("unconditional vs online inference vs the true partner id", play.add_partner,
                       play.run_partner, play.markdown_partner, play.plot_partner),
    "search_rule": Command("the search's choice rule (paper / mean / mean + warm start) with the learned and "
                           "a perfect world model, and the proposer alone", play.add_search_rule,
                           play.run_search_rule, play.markdown_search_rule, play.plot_search_rule),
    "realtime": Command("asynchronous agent at a fixed tick rate vs the synchronous agent", realtime.add_realtime,
                        realtime.run_realtime, realtime.markdown_realtime, realtime.plot_realtime),
}


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.ablations", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    for name, cmd in COMMANDS.items():
        cmd.add(sub.add_parser(name, help=cmd.help, description=cmd.help))
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    cmd = COMMANDS[args.command]
    torch.set_num_threads(args.threads)
    models = load_models(args.layout, args.untrained_tiny, args.device, cmd.needs, args.proposer)
    json_path, png_path = output_paths(args.command, args)
    start = time.perf_counter()
    result = header(args.command, args, models, argv)
    result.update(cmd.run(args, models))
    result["wall_s"] = round(time.perf_counter() - start, 2)
    result["png"] = png_path.name          # a name, never a path of this machine
    episodes = result.get("episodes_per_seat")
    print(f"## ablation {args.command} on {args.layout}: seed {args.seed}"
          + (f"; {episodes} episodes per seat (n = {2 * episodes} per cell) of {result['episode_steps']} steps"
             if episodes is not None else "")
          + f"; {models.source} models on {models.device}")
    if models.source != "shipped":
        print(f"WARNING: {TINY_NOTE}")
    print(cmd.markdown(result))
    cmd.plot(result, png_path)
    atomic_write_json(json_path, result)
    print(f"json: {json_path}\nplot: {png_path}\nwall: {result['wall_s']} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
