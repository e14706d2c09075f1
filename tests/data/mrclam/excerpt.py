"""Cut the first seconds of two UTIAS MRCLAM datasets into the test excerpts beside this file.

Every row is copied unchanged, with the files' four comment lines; a row is kept when its
time is within ``SECONDS`` of the dataset's first timestamp (the earliest time in any of
its ``Robot*_*.dat`` files). ``Barcodes.dat`` and ``Landmark_Groundtruth.dat`` are copied
whole. Run from the checkout, with the datasets' folder::

    .venv/bin/python tests/data/mrclam/excerpt.py /path/to/mrclam
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

#: seconds kept of each dataset: long enough for the importer tests' windows
SECONDS = {"Dataset7": 60.0, "Dataset1": 30.0}
HERE = Path(__file__).resolve().parent


def _time(line: str) -> float | None:
    return None if line.startswith("#") or not line.strip() else float(line.split(maxsplit=1)[0])


def first_time(folder: Path) -> float:
    """The earliest time of any row of any robot file of a dataset."""
    times = []
    for path in folder.glob("Robot*_*.dat"):
        with path.open() as fh:
            times.append(next(t for t in map(_time, fh) if t is not None))
    return min(times)


def cut(source: Path, dest: Path, seconds: float) -> None:
    """Copy ``source``'s dataset files into ``dest``, robot files cut to ``seconds``."""
    dest.mkdir(parents=True, exist_ok=True)
    t0 = first_time(source)
    for path in sorted(source.glob("*.dat")):
        if not path.name.startswith("Robot"):
            shutil.copyfile(path, dest / path.name)
            continue
        with path.open() as fh, (dest / path.name).open("w") as out:
            for line in fh:
                t = _time(line)
                if t is None or t - t0 <= seconds:
                    out.write(line)


if __name__ == "__main__":
    root = Path(sys.argv[1])
    for name, seconds in SECONDS.items():
        cut(root / name, HERE / name, seconds)
        print(f"{HERE / name}: first {seconds:g} s of {root / name}")
