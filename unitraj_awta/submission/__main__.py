"""python -m unitraj_awta.submission {av2,womd} --predictions PRED.npz --output OUT [options]

PRED.npz comes from ``python evaluate.py ckpt_path=... data.val_dir=<test cache> save_predictions=true``.
"""

from __future__ import annotations

import argparse

from unitraj_awta.submission.common import load_predictions


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m unitraj_awta.submission")
    sub = parser.add_subparsers(dest="challenge", required=True)
    a = sub.add_parser("av2", help="Argoverse 2 motion forecasting (parquet)")
    a.add_argument("--predictions", required=True)
    a.add_argument("--output", required=True, help="e.g. submission.parquet")
    a.add_argument("--focal-from", help="raw AV2 split dir: submit only each scenario's focal track")
    w = sub.add_parser("womd", help="Waymo Open Motion Dataset (MotionChallengeSubmission proto)")
    w.add_argument("--predictions", required=True)
    w.add_argument("--output", required=True, help="e.g. submission.binproto")
    w.add_argument("--account-name", required=True)
    w.add_argument("--method-name", required=True)
    w.add_argument("--authors", nargs="*", default=[])
    w.add_argument("--affiliation", default="")
    w.add_argument("--description", default="")
    w.add_argument("--method-link", default="")
    args = parser.parse_args(argv)
    preds = load_predictions(args.predictions)
    if args.challenge == "av2":
        from unitraj_awta.submission.av2 import focal_tracks_from_raw, write_av2_submission

        focal = focal_tracks_from_raw(args.focal_from) if args.focal_from else None
        out = write_av2_submission(preds, args.output, focal)
    else:
        from unitraj_awta.submission.womd import write_womd_submission

        out = write_womd_submission(preds, args.output, account_name=args.account_name,
                                    method_name=args.method_name, authors=args.authors,
                                    affiliation=args.affiliation, description=args.description,
                                    method_link=args.method_link)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
