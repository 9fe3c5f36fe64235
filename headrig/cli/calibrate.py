"""Calibrate a stereo camera from checkerboard or ChArUco image pairs and write the calibration file.

Examples::

    headrig calibrate --folder shots/ --cols 9 --rows 6 --square-mm 25 -o calib/stereo.yaml
    headrig calibrate --left 'shots/left_*.png' --right 'shots/right_*.png' --format kalibr -o camchain.yaml
    headrig calibrate --side-by-side 'shots/sbs_*.png' --board charuco --cols 7 --rows 5 \\
        --square-mm 40 --marker-mm 30 --format ros -o calib/

Pairs come from ``--folder`` (``left/`` + ``right/`` sub-folders or an EuRoC ``mav0``), two globs matched in
sorted order, or double-width side-by-side images. ``--cols``/``--rows`` count *inner corners* of a
checkerboard and *squares* of a ChArUco board. Prints the RMS reprojection errors (pixels); ``--json`` prints
them as one JSON object.
"""

from __future__ import annotations

import argparse
import glob
import json
import sys
from pathlib import Path

import numpy as np

from headrig.errors import CalibrationError, ConfigError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    src = parser.add_argument_group("image pairs (one of)")
    src.add_argument("--folder", help="folder with left/ and right/ (or an EuRoC mav0 folder)")
    src.add_argument("--left", help="glob of left images (sorted; pairs with --right)")
    src.add_argument("--right", help="glob of right images")
    src.add_argument("--side-by-side", dest="side_by_side", help="glob of double-width side-by-side images")
    src.add_argument("--swap", action="store_true", help="side-by-side images have the left camera on the right")
    board = parser.add_argument_group("board")
    board.add_argument("--board", choices=("checkerboard", "charuco"), default="checkerboard")
    board.add_argument("--cols", type=int, default=9, help="inner corners (checkerboard) or squares (ChArUco) across")
    board.add_argument("--rows", type=int, default=6, help="inner corners or squares down")
    board.add_argument("--square-mm", dest="square_mm", type=float, default=25.0, help="square side (mm)")
    board.add_argument("--marker-mm", dest="marker_mm", type=float, default=0.0, help="ChArUco marker side (mm)")
    board.add_argument("--dictionary", default="DICT_4X4_50", help="ChArUco ArUco dictionary (cv2.aruco name)")
    parser.add_argument("--model", choices=("plumb_bob", "rational_polynomial", "equidistant"), default="plumb_bob",
                        help="distortion model (plumb_bob = radtan k1 k2 p1 p2)")
    parser.add_argument("--format", choices=("opencv", "ros", "kalibr"), default="opencv",
                        help="output format (ros writes left.yaml + right.yaml into the --output folder)")
    parser.add_argument("-o", "--output", required=True, help="file to write (a folder for --format ros)")
    parser.add_argument("--min-pairs", dest="min_pairs", type=int, default=5, help="fewest usable pairs")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")


def _load(path: str) -> np.ndarray:
    import cv2

    image = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise CalibrationError(f"{path}: not a readable image")
    return image


def collect_pairs(args: argparse.Namespace) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[str]]:
    """The image pairs named on the command line (grey) and their names."""
    given = [bool(args.folder), bool(args.left or args.right), bool(args.side_by_side)]
    if sum(given) != 1:
        raise ConfigError("give exactly one of --folder, --left/--right, --side-by-side")
    pairs: list[tuple[np.ndarray, np.ndarray]] = []
    names: list[str] = []
    if args.side_by_side:
        for path in sorted(glob.glob(args.side_by_side)):
            image = _load(path)
            if image.shape[1] % 2:
                raise CalibrationError(f"{path}: side-by-side image width {image.shape[1]} is odd")
            half = image.shape[1] // 2
            a, b = image[:, :half], image[:, half:]
            pairs.append((b, a) if args.swap else (a, b))
            names.append(path)
    elif args.folder:
        from headrig.drivers.stereo.sources import ImageSequenceSource
        from headrig.errors import DeviceOpenError

        try:
            seq = ImageSequenceSource(args.folder, 1)
        except DeviceOpenError as exc:
            raise CalibrationError(str(exc)) from exc
        for _stamp, lp, rp in seq.items:
            pairs.append((_load(str(lp)), _load(str(rp))))
            names.append(lp.name)
    else:
        if not (args.left and args.right):
            raise ConfigError("--left and --right go together")
        lefts, rights = sorted(glob.glob(args.left)), sorted(glob.glob(args.right))
        if len(lefts) != len(rights):
            raise CalibrationError(f"--left matches {len(lefts)} files, --right {len(rights)}: they must pair up")
        for lp, rp in zip(lefts, rights):
            pairs.append((_load(lp), _load(rp)))
            names.append(Path(lp).name)
    if not pairs:
        raise CalibrationError("no images matched")
    return pairs, names


def main(args: argparse.Namespace) -> int:
    from headrig.calibration_io import save_calibration
    from headrig.fusion.calibration import BoardSpec, CalibrationModelError, calibrate_stereo

    pairs, _names = collect_pairs(args)
    try:
        board = BoardSpec(args.board, args.cols, args.rows, args.square_mm / 1000.0, args.marker_mm / 1000.0,
                          args.dictionary)
        result = calibrate_stereo(pairs, board, args.model, min_pairs=args.min_pairs)
    except CalibrationModelError as exc:
        raise CalibrationError(str(exc)) from exc
    written = save_calibration(result.calibration, args.output, args.format)
    calib = result.calibration
    summary = {
        "pairs_total": result.pairs_total,
        "pairs_used": result.pairs_used,
        "rms_left_px": round(result.rms_left_px, 4),
        "rms_right_px": round(result.rms_right_px, 4),
        "rms_stereo_px": round(result.rms_stereo_px, 4),
        "worst_pair_rms_px": round(max(result.per_pair_rms_px), 4),
        "image_size": list(calib.size),
        "fx_px": [round(calib.left.fx, 3), round(calib.right.fx, 3)],
        "baseline_mm": round(calib.baseline_m * 1000.0, 3),
        "hfov_deg": round(calib.left.hfov_deg(), 2),
        "written": [str(p) for p in written],
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"board found in both images of {result.pairs_used}/{result.pairs_total} pairs")
        print(f"RMS reprojection error: left {result.rms_left_px:.3f} px, right {result.rms_right_px:.3f} px, "
              f"stereo {result.rms_stereo_px:.3f} px (worst pair {max(result.per_pair_rms_px):.3f} px)")
        print(f"{calib.size[0]}x{calib.size[1]}, fx {calib.left.fx:.2f}/{calib.right.fx:.2f} px, "
              f"baseline {calib.baseline_m * 1000:.2f} mm, HFOV {calib.left.hfov_deg():.1f}°")
        print("wrote " + ", ".join(str(p) for p in written))
        if result.rms_stereo_px > 1.0:
            print("warning: stereo RMS above 1 px: check the board size and remove blurred views",
                  file=sys.stderr)
    return 0


def run(argv: list[str] | None = None) -> int:
    """Standalone entry (until the CLI dispatcher wires it): ``python -m headrig.cli.calibrate ...``."""
    parser = argparse.ArgumentParser(prog="headrig calibrate", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(parser)
    args = parser.parse_args(argv)
    from headrig.errors import HeadrigError

    try:
        return main(args)
    except HeadrigError as exc:
        print(f"headrig calibrate: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(run())
