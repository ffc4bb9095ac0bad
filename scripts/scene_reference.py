"""Print (or write into docs/guide/scenes.md) the shipped-scene list and the scene-file reference table,
generated from scenes/ and the schema.

    python scripts/scene_reference.py            # print the table
    python scripts/scene_reference.py --write    # replace the blocks between their markers
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from stereo_servo.robot import REPO_ROOT
from stereo_servo.scene import list_scenes, reference_table


def scene_list() -> str:
    rows = [f"| `{name}` | {desc} |" for name, desc in list_scenes()]
    return "\n".join(["| scene | description |", "|---|---|", *rows])


def replace_block(text: str, marker: str, body: str) -> str:
    begin, end = f"<!-- {marker}:begin -->", f"<!-- {marker}:end -->"
    a, b = text.index(begin) + len(begin), text.index(end)
    return text[:a] + "\n" + body + "\n" + text[b:]


def doc_files() -> list[Path]:
    """Where generated blocks may live: the README and the documentation site's pages."""
    return [REPO_ROOT / "README.md", *sorted((REPO_ROOT / "docs").rglob("*.md"))]


def block_file(marker: str) -> Path:
    """The one page that holds ``marker``'s block (a block in no page, or in two, is an error)."""
    begin = f"<!-- {marker}:begin -->"
    found = [p for p in doc_files() if begin in p.read_text()]
    if len(found) != 1:
        raise SystemExit(f"generated block {marker!r}: expected in exactly one of README.md and docs/**/*.md, "
                         f"found in {[str(p.relative_to(REPO_ROOT)) for p in found] or 'none'}")
    return found[0]


def stale_blocks(blocks: dict[str, str]) -> list[str]:
    """``marker (page)`` of each block whose page does not hold its generated body."""
    out = []
    for marker, body in blocks.items():
        page = block_file(marker)
        text = page.read_text()
        if replace_block(text, marker, body) != text:
            out.append(f"{marker} ({page.relative_to(REPO_ROOT)})")
    return out


def write_blocks(blocks: dict[str, str]) -> list[Path]:
    """Replace each block in its page; returns the pages changed."""
    changed = []
    for marker, body in blocks.items():
        page = block_file(marker)
        text = page.read_text()
        new = replace_block(text, marker, body)
        if new != text:
            page.write_text(new)
            changed.append(page)
    return changed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--write", action="store_true", help="update the blocks in place (README.md or their docs/ page)")
    args = ap.parse_args(argv)
    blocks = {"scene-list": scene_list(), "scene-reference": reference_table()}
    if not args.write:
        print("\n\n".join(blocks.values()))
        return 0
    for page in write_blocks(blocks):
        print(f"updated {page.relative_to(REPO_ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
