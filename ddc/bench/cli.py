"""``ddc bench <what>`` — speed figures printed as ratios against a baseline measured in the same run.

Never a pass/fail threshold: these machines are shared and noisy; the ratios are what to compare.
"""

from __future__ import annotations

import argparse


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ddc bench", description=__doc__)
    sub = parser.add_subparsers(dest="what", required=True)
    m = sub.add_parser("model", help="raw mj_step rate, dynamic-CoM, CRC, LowState encode/decode")
    m.add_argument("--seconds", type=float, default=1.0, help="length of the mj_step measurement (s)")
    lp = sub.add_parser("loop", help="LowState→LowCmd latency over Zenoh; lockstep ticks/s for K envs")
    lp.add_argument("--seconds", type=float, default=5.0, help="length of the realtime latency run (s)")
    lp.add_argument("--ticks", type=int, default=300, help="lockstep ticks per measurement")
    lp.add_argument("--envs", type=int, nargs="*", default=[1, 16], help="lockstep batch sizes K")
    sc = sub.add_parser("score", help="wall time to score the test split vs its physics-only lower bound")
    sc.add_argument("--policy", default="playback", help="policy to score (built-in or .onnx)")
    sc.add_argument("--envs", type=int, default=24, help="envs per lockstep sim worker")
    sc.add_argument("--workers", type=int, default=2, help="scoring workers (sim + controller pairs)")
    sc.add_argument("--limit", type=int, default=0, help="only the first N test clips (0: all 90)")
    sc.add_argument("--motions", default="", help="motion-set folder (default: the built default set)")
    mo = sub.add_parser("motions", help="motion-set build from nothing: wall, CPU-s, attempts per class")
    mo.add_argument("--per-class", type=int, default=100, help="clips per class (100: the 900-clip set)")
    mo.add_argument("--workers", type=int, default=2, help="worker processes")
    mo.add_argument("--classes", nargs="*", default=[], help="only these classes (default: all nine)")
    mo.add_argument("--out", default="", help="keep the build here (default: a temporary folder)")
    args = parser.parse_args(argv)
    if args.what == "motions":
        import ddc.bench.motions as motions

        return motions.main(per_class=args.per_class, workers=args.workers, classes=tuple(args.classes),
                            out=args.out)
    if args.what == "score":
        import ddc.bench.score as score

        return score.main(policy=args.policy, envs=args.envs, workers=args.workers, limit=args.limit,
                          motions=args.motions)
    if args.what == "model":
        import ddc.bench.model as model

        return model.main(args.seconds)
    import ddc.bench.loop as loop

    return loop.main(seconds=args.seconds, ticks=args.ticks, envs=tuple(args.envs))
