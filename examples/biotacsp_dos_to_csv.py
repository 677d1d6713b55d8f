"""The public BioTac SP direction-of-slip recording (BioTacSP-DoS) as one file to ``fingers-marl import``.

    python examples/biotacsp_dos_to_csv.py DOS_DIR OUT.csv [--finger mf] [--max-frames N]

DOS_DIR is a copy of the dataset's ``csvs`` folder (Zapata-Impata, Gil and Torres 2018,
github.com/yayaneath/BioTacSP-DoS; docs/sources.md, "Real recordings"): one sub-folder per class
(``t`` touch, a stable contact; ``n``, ``e``, ``s``, ``w``, ``cw``, ``aw`` slip in a direction),
one CSV per sequence named after its object and a number (``bottle20.csv``), each row one frame of
three sensors' 24 electrodes (``ff_e1`` .. ``th_e24``), about 93 frames per second, every sequence
starting in contact. The slip is moved over one sensor, the middle finger's (``mf``): the other two
only hold. This writes the import format of docs/real_data.md: ``sequence``, ``object``, ``label``
(``stable`` for ``t``, ``slip`` otherwise, one per sequence) and ``e1`` .. ``e24`` of the chosen
finger. Then:

    fingers-marl import OUT.csv --sensor biotac_sp --rate-hz 93
    python benchmarks/real_data.py OUT.csv --sensor biotac_sp --rate-hz 93
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
from pathlib import Path
from typing import NoReturn

#: the dataset's class folders: touch is a stable contact, every other class a slip
CLASS_LABELS = {"t": "stable", "n": "slip", "e": "slip", "s": "slip", "w": "slip", "cw": "slip", "aw": "slip"}
FINGERS = ("ff", "mf", "th")
ELECTRODES = 24


def fail(message: str) -> NoReturn:
    """Bad input: the message on stderr, exit code 2 (as the project's command line)."""
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(2)


def object_name(path: Path) -> str:
    """``bottle20.csv`` -> ``bottle``."""
    match = re.fullmatch(r"([a-z_]+?)\d+", path.stem)
    if match is None:
        fail(f"{path}: a sequence file is named OBJECT<number>.csv, not {path.name!r}")
    return match.group(1)


def sequences(dos_dir: Path) -> list[tuple[str, str, Path]]:
    """(label, class, file) of every sequence, classes and files in a fixed order."""
    if not dos_dir.is_dir():
        fail(f"DOS_DIR={str(dos_dir)!r} is not a folder (give the dataset's csvs folder)")
    found = []
    for folder in sorted(dos_dir.iterdir()):
        if folder.is_dir() and folder.name in CLASS_LABELS:
            found += [(CLASS_LABELS[folder.name], folder.name, f) for f in sorted(folder.glob("*.csv"))]
    if not found:
        fail(f"DOS_DIR={str(dos_dir)!r} has no class folder ({', '.join(CLASS_LABELS)}) "
             "with sequence files")
    return found


def convert(dos_dir: Path, out: Path, finger: str, max_frames: int | None) -> tuple[int, int]:
    """Write the import file; returns (sequences, frames)."""
    columns = [f"{finger}_e{k}" for k in range(1, ELECTRODES + 1)]
    n_sequences = n_frames = 0
    with out.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["sequence", "object", "label"] + [f"e{k}" for k in range(1, ELECTRODES + 1)])
        for label, klass, path in sequences(dos_dir):
            with path.open(newline="") as source:
                reader = csv.DictReader(source)
                missing = [c for c in columns if c not in (reader.fieldnames or [])]
                if missing:
                    fail(f"{path}: no column {missing[0]!r} (columns are "
                         f"{', '.join(reader.fieldnames or [])[:120]})")
                sequence = [f"{klass}_{path.stem}", object_name(path), label]
                for frame, row in enumerate(reader):
                    if max_frames is not None and frame >= max_frames:
                        break
                    writer.writerow(sequence + [row[c] for c in columns])
                    n_frames += 1
            n_sequences += 1
    return n_sequences, n_frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dos_dir", type=Path, help="the dataset's csvs folder")
    parser.add_argument("out", type=Path)
    parser.add_argument("--finger", default="mf", choices=FINGERS, help="whose sensor (the slip is on mf)")
    parser.add_argument("--max-frames", type=int, default=None,
                        help="keep at most this many frames a sequence")
    args = parser.parse_args()
    if args.max_frames is not None and args.max_frames < 1:
        parser.error(f"--max-frames={args.max_frames} is not allowed; it must be at least 1")
    n_sequences, n_frames = convert(args.dos_dir, args.out, args.finger, args.max_frames)
    print(f"wrote {args.out}: {n_sequences} sequences, {n_frames} frames", file=sys.stderr)


if __name__ == "__main__":
    main()
