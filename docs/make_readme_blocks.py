"""Run the commands README.md shows and write what they print between its marker comments.

Each block of README.md between ``<!-- begin: NAME -->`` and ``<!-- end -->`` is the output of the
commands of :data:`BLOCKS` under that name, run in a fresh temporary folder on the public data
(``../shared/data`` next to the repository, or ``--data DIR``). Machine-dependent parts are
normalised: the data's absolute paths become the names the README uses (``~/.cache/wifislam/
uw-floor.txt``, ``$DATA``) and the temporary folder disappears. Times (``in 8.9 s``) are written as
measured and ignored by the check (:func:`normalise_times`).

    python docs/make_readme_blocks.py              # regenerate the blocks in README.md
    python docs/make_readme_blocks.py --check      # exit 1 (with a diff) if a block is stale
    python docs/make_readme_blocks.py --only uw-tutorial

``tests/test_readme.py`` runs the same commands and checks the README's blocks.
"""

from __future__ import annotations

import argparse
import difflib
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DEFAULT_DATA = ROOT / ".." / "shared" / "data"

#: the UW robot file, relative to the data folder, and the name the README's tutorial gives it
UW_FILE = "uw_robot_wireless/uw-floor.txt"
UW_SHOWN = "~/.cache/wifislam/uw-floor.txt"

#: name -> {"commands": [(shown command, argv)], "head": keep only the first lines of the output}
#: ``{UW}`` and ``{DATA}`` in argv are the real paths; the shown command uses the README's names.
BLOCKS: dict[str, dict] = {
    "uw-tutorial": {
        "commands": [
            ("wifislam fit $UW --out run", ["fit", "{UW}", "--out", "run"]),
            ("wifislam localize run $UW --out lap2.csv",
             ["localize", "run", "{UW}", "--out", "lap2.csv"]),
            ("wifislam evaluate run $UW", ["evaluate", "run", "{UW}"]),
        ],
    },
    "phone-info": {
        "commands": [
            ("wifislam info $DATA/ilc2_site2_F4/imu_wifi/",
             ["info", "{DATA}/ilc2_site2_F4/imu_wifi/"]),
        ],
        "head": 10,
    },
}

BEGIN = "<!-- begin: {name} -->"
END = "<!-- end -->"

_TIME = re.compile(r"\bin \d+(?:\.\d+)? ?(?:ms|s|min|h)\b")
#: the time stamp of a fit's stage line, ``[   0.1 s] fitting ...``
_STAGE = re.compile(r"^\[ *\d+(?:\.\d+)? s\]", re.MULTILINE)


def normalise_times(text: str) -> str:
    """``in 8.9 s`` -> ``in <time>`` and a stage line's ``[   0.1 s]`` -> ``[<time>]``: the run
    times of a command, which differ between machines."""
    return _STAGE.sub("[<time>]", _TIME.sub("in <time>", text))


def _environment() -> dict[str, str]:
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")
    env["PYTHONUNBUFFERED"] = "1"  # stdout and stderr interleaved as on a terminal
    env.pop("WIFISLAM_DEBUG", None)
    return env


def _normalise_paths(text: str, data: Path, workdir: Path) -> str:
    uw = data / UW_FILE
    pairs = [(str(uw.resolve()), UW_SHOWN), (str(uw), UW_SHOWN),
             (str(data.resolve()), "$DATA"), (str(data), "$DATA"),
             (str(workdir.resolve()) + os.sep, ""), (str(workdir) + os.sep, ""),
             (str(workdir.resolve()), "."), (str(workdir), ".")]
    for real, shown in pairs:
        text = text.replace(real, shown)
    return text


def generate(name: str, data: Path = DEFAULT_DATA) -> str:
    """The text of block ``name``: each shown command after ``$ ``, then what it printed."""
    spec = BLOCKS[name]
    data = Path(data)
    out: list[str] = []
    with tempfile.TemporaryDirectory(prefix="wifislam-readme-") as tmp:
        workdir = Path(tmp)
        for shown, argv in spec["commands"]:
            args = [a.format(UW=data / UW_FILE, DATA=data) for a in argv]
            proc = subprocess.run([sys.executable, "-m", "wifislam", *args], cwd=workdir,
                                  env=_environment(), stdin=subprocess.DEVNULL,
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            if proc.returncode != 0:
                raise RuntimeError(f"{shown!r} exited with {proc.returncode}:\n{proc.stdout}")
            lines = _normalise_paths(proc.stdout, data, workdir).rstrip("\n").splitlines()
            if spec.get("head") and len(lines) > spec["head"]:
                lines = lines[: spec["head"]] + ["..."]
            out.append(f"$ {shown}")
            out.extend(line.rstrip() for line in lines)
    return "\n".join(out) + "\n"


def _fenced(body: str) -> str:
    return f"```text\n{body}```"


def _span(text: str, name: str) -> tuple[int, int]:
    """Start and end offsets of block ``name``'s content (between its markers) in ``text``."""
    begin = BEGIN.format(name=name)
    start = text.find(begin)
    if start < 0:
        raise KeyError(f"README.md has no {begin}")
    start += len(begin)
    end = text.find(END, start)
    if end < 0:
        raise KeyError(f"README.md's block {name!r} has no {END}")
    return start, end


def readme_block(name: str, readme: Path = README) -> str:
    """The text inside block ``name`` of the README, without its code fence."""
    text = readme.read_text(encoding="utf-8")
    start, end = _span(text, name)
    body = text[start:end].strip("\n")
    if body.startswith("```text\n") and body.endswith("```"):
        body = body[len("```text\n"):-3]
    return body


def write_block(name: str, body: str, readme: Path = README) -> bool:
    """Put ``body`` into block ``name``; True when the README changed."""
    text = readme.read_text(encoding="utf-8")
    start, end = _span(text, name)
    new = text[:start] + "\n" + _fenced(body) + "\n" + text[end:]
    if new != text:
        readme.write_text(new, encoding="utf-8")
        return True
    return False


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA,
                        help="folder of the public data sets (default ../shared/data)")
    parser.add_argument("--check", action="store_true",
                        help="compare instead of writing; exit 1 when a block is stale")
    parser.add_argument("--only", nargs="+", choices=sorted(BLOCKS), help="these blocks only")
    args = parser.parse_args(argv)
    if not args.data.is_dir():
        parser.error(f"no data folder {args.data}")
    stale = 0
    for name in args.only or BLOCKS:
        body = generate(name, args.data)
        if args.check:
            have, want = normalise_times(readme_block(name)), normalise_times(body)
            if have != want:
                stale += 1
                sys.stdout.writelines(difflib.unified_diff(
                    have.splitlines(True), want.splitlines(True), "README.md", name))
            print(f"{name}: {'stale' if have != want else 'up to date'}")
        else:
            print(f"{name}: {'written' if write_block(name, body) else 'unchanged'}")
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
