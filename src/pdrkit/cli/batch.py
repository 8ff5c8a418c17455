"""``pdrkit batch CORPUS_DIR --out DIR [--scheduler tcp://HOST:8786] [--jobs N] [--no-figures]``."""

from __future__ import annotations


def register(sub) -> None:
    import argparse

    p = sub.add_parser(
        "batch",
        help="run every recording below a folder (locally or on a Dask cluster) into one results table",
        description="Run the pipeline on every recording below CORPUS_DIR (with or without a .truth.json "
        "sidecar), write each run's files under DIR/<relative path>/ and one table, DIR/results.parquet "
        "and DIR/results.csv, with a row per recording (status, error, steps, distances, heading reference, "
        "duration, and the metrics where truth exists). A rerun skips the recordings whose outputs are "
        "complete and whose input is unchanged. A recording that fails is a row, never the end of the batch.",
    )
    p.add_argument("corpus", metavar="CORPUS_DIR", help="folder searched for recordings")
    p.add_argument("--out", required=True, help="output folder (created)")
    p.add_argument("--jobs", type=int, default=None, help="local worker processes (default 2; not with --scheduler)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on an existing Dask distributed cluster, e.g. tcp://HOST:8786 (pip install 'pdrkit[cluster]')")
    p.add_argument("--ship-data", action="store_true",
                   help="send each recording's bytes to the workers and their outputs back (no shared folder needed)")
    p.add_argument("--figures", action=argparse.BooleanOptionalAction, default=True,
                   help="draw the PNG figures of every run (default: yes)")
    p.add_argument("--profile", help="step-length profile from 'pdrkit calibrate'")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=main)


def main(args) -> int:
    from .. import batch
    from ..errors import PdrkitError
    from ..evaluation import default_jobs
    from ..step_length import StepLengthProfile, load_profile

    if args.scheduler and args.jobs is not None:
        raise PdrkitError("--jobs is the number of local workers; with --scheduler the cluster has its own")
    if args.ship_data and not args.scheduler:
        raise PdrkitError("--ship-data sends recordings to Dask workers: give --scheduler too")
    jobs = default_jobs() if args.jobs is None else args.jobs
    if jobs < 1:
        raise PdrkitError(f"--jobs must be at least 1; got {jobs}")
    profile = load_profile(args.profile) if args.profile else StepLengthProfile()
    settings = batch.BatchSettings(figures=args.figures, profile=profile)
    rep = batch.run_batch(args.corpus, args.out, settings=settings, jobs=jobs, scheduler=args.scheduler,
                          ship_data=args.ship_data, progress=not args.no_progress)
    total = len(rep.rows)
    if rep.ran == 0:
        print(f"nothing to do: all {total} recordings have complete outputs and unchanged inputs")
    else:
        failed = sum(r["status"] != "ok" for r in rep.rows)
        print(f"ran {rep.ran} of {total} recordings in {rep.elapsed_s:.1f} s "
              f"({rep.reused} unchanged, skipped); {failed} failed in all")
    for r in rep.rows:
        if r["status"] != "ok":
            print(f"  failed {r['path']}: {r['error']}")
    if rep.unclaimed:
        print(f"  {len(rep.unclaimed)} other files were not taken for recordings (no reader recognises them, "
              f"or they are a recording's motion-capture reference), e.g. {rep.unclaimed[0]}")
    print(f"  wrote {', '.join(str(p) for p in rep.tables)}")
    return 0
