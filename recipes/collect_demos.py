"""Record the expert's demonstrations over a scenario set (End2Race stage 1).

    python recipes/collect_demos.py                       # lattice on austin_grid_v1, 720 scenarios
    python recipes/collect_demos.py --limit 40 --expert pure_pursuit --out runs/demos_pp

Needs F1TENTH_H2H_TRACKS for the paper tracks (``--set procedural_grid_v1`` runs
offline). Rerun the same command after an interruption: finished shards are kept.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from f1tenth_h2h.config_args import parse_config


@dataclass
class Args:
    set: str = field(default="austin_grid_v1", metadata={"help": "scenario set name or JSON path"})
    out: str = field(default="runs/demos/austin_lattice",
                     metadata={"help": "dataset folder (resumed if it holds the same config)"})
    expert: str = field(default="lattice", metadata={"help": "agent spec driving the ego"})
    workers: int = field(default=2, metadata={"help": "parallel processes"})
    chunk_size: int = field(default=40, metadata={"help": "scenarios simulated together (one shard each)"})
    beam_stride: int = field(default=8, metadata={"help": "record every k-th of the 1440 beams (8 -> 180)"})
    limit: int = field(default=0, metadata={"help": "record only a random subset of this many scenarios (0 = all)"})
    seed: int = field(default=0, metadata={"help": "seed of the --limit subset"})


def parse_args(argv: list[str] | None = None) -> Args:
    return parse_config(Args, __doc__.split("\n")[0], argv)[1]


def main() -> None:
    from f1tenth_h2h.scenarios import load_scenario_set
    from f1tenth_h2h.training import DemonstrationDataset, collect_demonstrations

    args = parse_args()
    scenarios = load_scenario_set(args.set)
    if args.limit:
        scenarios = scenarios.subset(args.limit, seed=args.seed)
    print(f"collecting {len(scenarios)} scenarios of {args.set} with expert {args.expert!r} -> {args.out}")
    path = collect_demonstrations(scenarios, args.out, expert=args.expert, workers=args.workers,
                                  chunk_size=args.chunk_size, beam_stride=args.beam_stride)
    print(DemonstrationDataset(path).summary())


if __name__ == "__main__":
    main()
