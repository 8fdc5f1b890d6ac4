"""The ``swreg campaign`` options and command (standard library only until the command runs)."""

import sys

from cosim.progress import bar_text, draw_line

__all__ = ["HELP", "EXAMPLES", "add_arguments", "run"]

HELP = "robustness campaign: many random switching scenarios, batched (Dask optional)"
EXAMPLES = ["swreg campaign design.json --runs 100000 --samples 100 -o campaign-out",
            "swreg campaign design.json --runs 1000000 --samples 100 --signal dwell:5 --workers 2 -o c2",
            "swreg campaign my_system.json design.json --runs 1000 --samples 400 --signal markov:0.1 "
            "--x0-scale 0.5 -o c3"]


def add_arguments(p, add_state_options):
    """The campaign's options on parser ``p`` (``add_state_options(p)`` adds ``--x0/--xg0/--xr0``)."""
    p.add_argument("files", nargs="+", metavar="[SPEC] DESIGN",
                   help="optional spec file, then the design file (spec default: the one inside the design, "
                        "else the built-in example)")
    p.add_argument("--runs", type=int, required=True, metavar="R", help="number of scenarios")
    p.add_argument("--samples", type=int, required=True, metavar="K", help="samples per scenario")
    p.add_argument("--signal", default="iid", metavar="iid|dwell:D|markov:P|witness",
                   help="switching-signal family (default iid; see the README)")
    p.add_argument("--x0-scale", type=float, default=1.0, metavar="S",
                   help="initial states uniform in nominal ± S, every component (default 1; 0: fixed)")
    add_state_options(p)
    p.add_argument("--tol", type=float, default=1e-3, help="settling tolerance on max_j |e_j| (default 1e-3)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="root seed (default 0)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, metavar="N",
                       help="start a Dask LocalCluster of N workers (at most the CPUs swreg may use)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS", help="use an existing Dask scheduler")
    p.add_argument("--chunk-runs", type=int, default=None, metavar="R", help="runs per task (does not change results)")
    p.add_argument("--worst", type=int, default=3, metavar="K", help="worst runs to report and replay (default 3)")
    p.add_argument("--no-replay", action="store_true", help="do not co-simulate the worst runs with the FMUs")
    p.add_argument("--search", type=int, default=20, metavar="ITER",
                   help="moves of the worst-case search within the signal family (default 20; 0: no search)")
    p.add_argument("--search-seconds", type=float, default=30.0, metavar="S",
                   help="time budget of the worst-case search (default 30)")
    p.add_argument("-o", "--out", default="campaign-out", metavar="DIR", help="output folder (default campaign-out)")
    p.add_argument("--force", action="store_true", help="replace the campaign files in an existing folder")


def _bar(done, total):
    draw_line(sys.stderr, bar_text("campaign", done, total, "runs") + ("\n" if done == total else ""))


def run(args, out, load):
    """Run ``swreg campaign``; ``load(files)`` gives ``(spec, design)``.  Returns the exit code."""
    from cosim.campaign.config import CampaignConfig
    from cosim.campaign.run import run_campaign
    from plant_fmu.errors import SwregError

    if len(args.files) not in (1, 2):
        raise SwregError("campaign takes [SPEC] DESIGN.json")
    cfg = CampaignConfig(runs=args.runs, samples=args.samples, signal=args.signal, seed=args.seed,
                         x0_scale=args.x0_scale, x0=args.x0, xg0=args.xg0, xr0=args.xr0, tol=args.tol,
                         worst=args.worst, replay=not args.no_replay, search_iterations=args.search,
                         search_seconds=args.search_seconds, workers=args.workers, scheduler=args.scheduler,
                         chunk_runs=args.chunk_runs, out=args.out, force=args.force)
    spec, design = load(args.files)
    if cfg.workers is not None or cfg.scheduler is not None:
        from cosim.campaign.execute import silence_distributed

        silence_distributed()  # for the rest of the process: one line on failure, never a page of Dask's logs
    result = run_campaign(spec, design, cfg, progress=_bar if sys.stderr.isatty() else None)
    print(result.text(), file=out)
    print(f"results in {args.out}/ (campaign.json, runs.parquet, envelope.png)", file=out)
    return 0
