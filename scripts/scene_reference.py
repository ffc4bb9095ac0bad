"""Print (or write into README.md) the scene-file reference table, generated from the schema.

    python scripts/scene_reference.py            # print the table
    python scripts/scene_reference.py --write    # replace the table between the README markers
"""

from __future__ import annotations

import argparse
import sys

from stereo_servo.robot import REPO_ROOT
from stereo_servo.scene import reference_table

BEGIN, END = "<!-- scene-reference:begin -->", "<!-- scene-reference:end -->"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--write", action="store_true", help="update README.md in place")
    args = ap.parse_args(argv)
    table = reference_table()
    if not args.write:
        print(table)
        return 0
    readme = REPO_ROOT / "README.md"
    text = readme.read_text()
    a, b = text.index(BEGIN) + len(BEGIN), text.index(END)
    readme.write_text(text[:a] + "\n" + table + "\n" + text[b:])
    print(f"updated {readme}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
