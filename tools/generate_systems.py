"""Rewrite the built-in systems' generated modules (kernels/generated/) from their Lagrangians.

    python -m tools.generate_systems          # rewrite every module that differs
    python -m tools.generate_systems --check  # exit 1 if any shipped module is out of date

tests/test_systems.py checks that the shipped modules are what this writes.
"""

import sys
from pathlib import Path

from dpwarp.systems import SYSTEMS, generated_source

FOLDER = Path(__file__).resolve().parent.parent / "kernels" / "generated"


def main(argv=None) -> int:
    check = "--check" in (argv if argv is not None else sys.argv[1:])
    stale = []
    for system in SYSTEMS.values():
        path = FOLDER / (system.module.rpartition(".")[2] + ".py")
        source = generated_source(system)
        if not path.is_file() or path.read_text(encoding="utf-8") != source:
            stale.append(path.name)
            if not check:
                path.write_text(source, encoding="utf-8")
    print(("out of date: " if check else "rewritten: ") + (", ".join(stale) or "none"))
    return 1 if check and stale else 0


if __name__ == "__main__":
    sys.exit(main())
