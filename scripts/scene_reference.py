"""Print (or write into README.md) the shipped-scene list and the scene-file reference table,
generated from scenes/ and the schema.

    python scripts/scene_reference.py            # print the table
    python scripts/scene_reference.py --write    # replace the table between the README markers
"""

from __future__ import annotations

import argparse
import sys

from stereo_servo.robot import REPO_ROOT
from stereo_servo.scene import list_scenes, reference_table


def scene_list() -> str:
    rows = [f"| `{name}` | {desc} |" for name, desc in list_scenes()]
    return "\n".join(["| scene | description |", "|---|---|", *rows])


def replace_block(text: str, marker: str, body: str) -> str:
    begin, end = f"<!-- {marker}:begin -->", f"<!-- {marker}:end -->"
    a, b = text.index(begin) + len(begin), text.index(end)
    return text[:a] + "\n" + body + "\n" + text[b:]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--write", action="store_true", help="update README.md in place")
    args = ap.parse_args(argv)
    blocks = {"scene-list": scene_list(), "scene-reference": reference_table()}
    if not args.write:
        print("\n\n".join(blocks.values()))
        return 0
    readme = REPO_ROOT / "README.md"
    text = readme.read_text()
    for marker, body in blocks.items():
        text = replace_block(text, marker, body)
    readme.write_text(text)
    print(f"updated {readme}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
