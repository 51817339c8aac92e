"""``make bench``: runs every benchmark and prints Markdown for docs/benchmarks.md."""
from __future__ import annotations

from bench import batch_generation


def main() -> None:
    for channels in (("rgb", "depth"), ("rgb", "depth", "normals")):
        rows = batch_generation.main(300, 20, channels)
        print(batch_generation.report(rows, 300, channels))
        print()


if __name__ == "__main__":
    main()
