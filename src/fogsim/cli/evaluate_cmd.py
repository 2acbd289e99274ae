"""``fogsim evaluate``: score predictions against ground truth (docs/metrics.md#the-command-line)."""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
from pathlib import Path

from fogsim.cli.common import nonnegative_int, positive_float
from fogsim.errors import FogsimInputError

EPILOG = """examples:
  fogsim evaluate dehazed/ clear/ --json scores.json --csv scores.csv
  fogsim evaluate dehazed/ clear/ -o scores.json
  fogsim evaluate dehazed/ clear/ --metrics psnr,ssim --data-range 1.0      # float .npy outputs
  fogsim evaluate pred_trainIds/ gtFine/val/ --task segmentation \\
      --gt-suffix _gtFine_labelTrainIds --pred-suffix _leftImg8bit
  fogsim evaluate pred_labelIds/ gtFine/val/ --task segmentation --label-ids \\
      --gt-suffix _gtFine_labelIds --pred-suffix _leftImg8bit
  fogsim evaluate detections.json instances_val.json --task detection   # COCO json files

scales (image task): 8-bit files are in [0, 255] and 16-bit ones in [0, 65535], or in
[0, W] with W = --int-peak (4095 for 12-bit data in 16-bit PNGs, 1023 for 10-bit); float (or
int32 ...) .npy images are in [0, R], R = --data-range (default 1 for a float against an
8/16-bit file, which is rescaled to [0, R]; otherwise required). A float prediction in
[0, 255] against 8-bit ground truth: --data-range 255; in [0, 1]: no option (or --data-range
1). A float against a 16-bit file that peaks at or below 4095 needs --int-peak. Two 8-bit (or
two 16-bit) files: R or W replaces their peak. 8-bit against 16-bit is refused.

options of another task (--metrics with --task detection, --num-classes with --task image,
...) are refused, not ignored.

pairing: files are paired by name stem (the file name without its suffix and without
--pred-suffix/--gt-suffix at its end; sub-folders are ignored unless --match path); files
without a partner are reported, never silently dropped.
"""


#: Most classes ``--num-classes`` takes (``fogsim.metrics.segmentation.MAX_CLASSES``: the
#: confusion matrix is dense).
MAX_CLASSES = 4096

#: The options of one task (dest, flag, tasks): any other task refuses them when given.
_TASK_OPTIONS = (
    ("metrics", "--metrics", ("image",)),
    ("data_range", "--data-range", ("image",)),
    ("int_peak", "--int-peak", ("image",)),
    ("num_classes", "--num-classes", ("segmentation",)),
    ("ignore_index", "--ignore-index", ("segmentation",)),
    ("label_ids", "--label-ids", ("segmentation",)),
    ("per_class", "--per-class", ("detection",)),
    ("pred_suffix", "--pred-suffix", ("image", "segmentation")),
    ("gt_suffix", "--gt-suffix", ("image", "segmentation")),
    ("match", "--match", ("image", "segmentation")),
)

_WHY_NOT = {
    "image": "",
    "segmentation": " (segmentation reports IoU and pixel accuracy)",
    "detection": " (detection scores two COCO json files with COCOeval)",
}


def _ignore_index(text: str) -> int | str:
    """argparse type of --ignore-index: an integer, or ``"none"`` (no ignored value)."""
    if text.strip().lower() == "none":
        return "none"
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--ignore-index must be an integer or none, got {text!r}") from None


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="score predictions against ground truth (PSNR, SSIM, "
                       "CIEDE2000, mIoU, COCO AP)",
                       description="Score a folder of predictions against a folder of ground "
                       "truth: image quality (PSNR, SSIM with the Wang et al. 2004 parameters, "
                       "mean CIEDE2000), semantic segmentation (Cityscapes-style confusion "
                       "matrix, per-class IoU, mIoU) or, for two COCO json files, detection AP "
                       "through pycocotools.",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("pred", metavar="PRED", help="folder of predictions (detection: a COCO "
                   "result json)")
    p.add_argument("gt", metavar="GT", help="folder of ground truth (detection: a COCO "
                   "annotation json)")
    p.add_argument("--task", choices=("image", "segmentation", "detection"), default="image",
                   help="image (default): full-reference image quality; segmentation: label "
                   "maps; detection: COCO json files")
    g = p.add_argument_group("image task")
    g.add_argument("--metrics", metavar="LIST",
                   help="comma-separated, from psnr, ssim, ciede2000, fog_density (default "
                   "psnr,ssim,ciede2000; fog_density needs fogsim.estimate)")
    g.add_argument("--data-range", type=positive_float("--data-range"), metavar="R",
                   help="peak value R of the float (or int32 ...) .npy images, which are taken in "
                   "[0, R]; 8-bit and 16-bit files keep their own scale (255, 65535) and are "
                   "rescaled to [0, R] against a float one. Default: 1 for a float against an "
                   "8/16-bit image; otherwise required. For two 8-bit (or two "
                   "16-bit) files it replaces their peak (e.g. 4095 for 12-bit data)"),
    g.add_argument("--int-peak", type=positive_float("--int-peak"), metavar="W",
                   help="white level W of the 8-bit and 16-bit files, which are taken in [0, W] "
                   "(default their dtype's 255, 65535): 4095 for 12-bit data in 16-bit PNGs, "
                   "1023 for 10-bit. Needed for a float image against a 16-bit file that peaks "
                   "at or below 4095 (65535 for a dark 16-bit image)")
    s = p.add_argument_group("segmentation task")
    s.add_argument("--num-classes", type=nonnegative_int("--num-classes", 1, MAX_CLASSES),
                   metavar="K", help="number of classes, ids 0..K-1, at most "
                   f"{MAX_CLASSES} (default 19: the Cityscapes training classes)")
    s.add_argument("--ignore-index", type=_ignore_index, metavar="I",
                   help="ground-truth value to ignore (default 255; none: every value is a "
                   "class); a prediction of it counts as a false negative")
    s.add_argument("--label-ids", nargs="?", const="both", choices=("both", "gt", "pred"),
                   help="the maps hold Cityscapes label ids (0-33), not train ids: convert them "
                   "(both, the default when the flag is given; or only gt / pred)")
    d = p.add_argument_group("detection task")
    d.add_argument("--per-class", action="store_true", help="print the AP of each category")
    m = p.add_argument_group("pairing")
    m.add_argument("--pred-suffix", metavar="S",
                   help="end of the prediction stems to drop for pairing (e.g. _leftImg8bit); "
                   "files without it are skipped")
    m.add_argument("--gt-suffix", metavar="S",
                   help="end of the ground-truth stems to drop for pairing (e.g. "
                   "_gtFine_labelIds); files without it are skipped")
    m.add_argument("--match", choices=("name", "path"),
                   help="pair by file name (default) or by relative path")
    o = p.add_argument_group("output")
    o.add_argument("-o", "--output", metavar="OUT", help="write the results to OUT.json (as "
                   "--json) or OUT.csv (as --csv), by its suffix")
    o.add_argument("--json", metavar="OUT", help="write the summary, every row and the unpaired "
                   "files as JSON to OUT.json (- for stdout)")
    o.add_argument("--csv", metavar="OUT", help="write one CSV row per file (detection: per "
                   "category) to OUT.csv")
    o.add_argument("--no-progress", action="store_true", help="no progress bar (it shows only "
                   "on a terminal anyway)")
    p.set_defaults(func=run)


def _fmt(v) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if math.isinf(v) else f"{v:.4f}")
    return str(v)


def _csv_text(rows: list[dict]) -> str:
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(v) if isinstance(v, float) and not math.isfinite(v) else v)
                    for k, v in r.items()})
    return buf.getvalue()


def _check_outputs(args) -> None:
    from fogsim.io.atomic import check_output_path, protect_inputs

    if args.output is not None:
        kind = Path(args.output).suffix.lower()
        if kind not in (".json", ".csv"):
            raise FogsimInputError(f"-o {args.output}: expected a .json or .csv file name")
        other = "--json" if kind == ".json" else "--csv"
        if getattr(args, other[2:]) is not None:
            raise FogsimInputError(f"-o {args.output}: give -o or {other}, not both")
        setattr(args, other[2:], args.output)
    if args.task == "detection":
        protect_inputs((args.pred, "PRED result json"), (args.gt, "GT annotation json"))
    if args.json is not None and args.json != "-":
        check_output_path(args.json, "--json")
        _check_report_path(args.json, "--json", ".json")
    if args.csv is not None:
        if args.csv == "-":
            raise FogsimInputError("--csv -: expected a file name")
        check_output_path(args.csv, "--csv")
        _check_report_path(args.csv, "--csv", ".csv")


def _check_report_path(path: str, option: str, suffix: str) -> None:
    """A report file needs ``suffix`` (as ``-o``). This also keeps it off the inputs: pairing
    reads only image, label and array files (``fogsim.metrics.folders``), and the detection
    json files PRED/GT are protected inputs of the call."""
    if Path(path).suffix.lower() != suffix:
        raise FogsimInputError(f"{option} {path}: expected a {suffix} file name"
                               + (" (or - for stdout)" if option == "--json" else ""))


def _write(args, record: dict, rows: list[dict]) -> None:
    from fogsim.io.atomic import atomic_write_bytes, atomic_write_text
    from fogsim.datasets.manifest import json_safe

    if args.json is not None:
        text = json.dumps(json_safe(record), indent=2, allow_nan=False) + "\n"
        if args.json == "-":
            sys.stdout.write(text)
        else:
            atomic_write_text(args.json, text)
    if args.csv is not None:
        from fogsim.io.csv_text import csv_bytes

        atomic_write_bytes(args.csv, csv_bytes(_csv_text(rows)))


def _run_detection(args) -> int:
    from fogsim.metrics.detection import COCO_STATS, coco_ap

    res = coco_ap(args.pred, args.gt)
    table = res["per_class_table"]  # one row per category id (names may repeat)
    rows = [{"category": r["category"], "category_id": r["category_id"], "AP": r["AP"]}
            for r in table]
    summary = {k: v for k, v in res.items() if k not in ("per_class", "per_class_table")}
    _write(args, {"task": "detection", "summary": summary, "per_class": res["per_class"],
                  "categories": rows}, rows)
    if args.json != "-":
        print(f"{res['num_images']} images, {res['num_ground_truth']} ground-truth boxes, "
              f"{res['num_detections']} detections (COCOeval, bbox)")
        print("  ".join(f"{k} {_fmt(res[k])}" for k in COCO_STATS[:6]))
        print("  ".join(f"{k} {_fmt(res[k])}" for k in COCO_STATS[6:]))
        if args.per_class:
            for r in rows:
                print(f"  {r['category']:<24} AP {_fmt(r['AP'])}")
    return 0


def _refuse_foreign_options(args) -> None:
    """Refuse an option given for a task it does not apply to (never ignore it silently)."""
    for dest, flag, tasks in _TASK_OPTIONS:
        value = getattr(args, dest, None)
        if args.task not in tasks and value is not None and value is not False:  # 0 is given
            only = " or ".join(f"--task {t}" for t in tasks)
            raise FogsimInputError(f"{flag}: only for {only}{_WHY_NOT[args.task]}")


def run(args: argparse.Namespace) -> int:
    from fogsim.metrics.folders import evaluate_folders

    _refuse_foreign_options(args)
    _check_outputs(args)
    if args.task == "detection":
        return _run_detection(args)
    if args.task == "image":
        text = "psnr,ssim,ciede2000" if args.metrics is None else args.metrics
        metrics = [m.strip() for m in text.split(",") if m.strip()]
    else:
        metrics = None
    ignore_index = {None: 255, "none": None}.get(args.ignore_index, args.ignore_index)
    res = evaluate_folders(args.pred, args.gt, metrics, args.task, data_range=args.data_range,
                           int_peak=args.int_peak,
                           num_classes=19 if args.num_classes is None else args.num_classes,
                           ignore_index=ignore_index, label_ids=args.label_ids or False,
                           pred_suffix=args.pred_suffix or "", gt_suffix=args.gt_suffix or "",
                           match=args.match or "name",
                           progress=False if args.no_progress else None)
    for f in res.unpaired_pred:
        print(f"fogsim evaluate: warning: {f}: prediction without ground truth (skipped)",
              file=sys.stderr)
    for f in res.unpaired_gt:
        print(f"fogsim evaluate: warning: {f}: ground truth without prediction (skipped)",
              file=sys.stderr)
    for f in res.gt_without_labels:
        print(f"fogsim evaluate: warning: {f}: no labelled pixels in the ground truth (every "
              f"pixel is --ignore-index {ignore_index}; adds nothing to the scores)", file=sys.stderr)
    _write(args, res.to_dict(), res.rows)
    if args.json == "-":
        return 0
    s = res.summary
    unpaired = f" ({s['unpaired_pred']} predictions and {s['unpaired_gt']} ground truths unpaired)" \
        if s["unpaired_pred"] or s["unpaired_gt"] else ""
    print(f"{s['files']} pair{'' if s['files'] == 1 else 's'}{unpaired}")
    if args.task == "image":
        units = {"psnr": " dB"}
        print("mean " + "  ".join(f"{m} {_fmt(s[m])}{units.get(m, '')}" for m in metrics))
    else:
        absent = [k for k, v in s["per_class_iou"].items() if math.isnan(v)]
        print(f"mIoU {_fmt(s['miou'])} over {len(s['per_class_iou']) - len(absent)} classes"
              + (f" ({len(absent)} absent from ground truth and prediction: NaN, not averaged)"
                 if absent else "") + f", pixel accuracy {_fmt(s['pixel_accuracy'])}")
        for k, v in s["per_class_iou"].items():
            print(f"  {k:<24} IoU {_fmt(v)}")
    return 0
