"""`make bench`: run every benchmark script in turn (each writes benchmarks/results/<name>.json)."""

from __future__ import annotations

import importlib
import pkgutil
import sys

import benchmarks


def main() -> int:
    names = sorted(m.name for m in pkgutil.iter_modules(benchmarks.__path__) if m.name.startswith("bench_"))
    failed = []
    for name in names:
        print(f"\n## {name}\n", flush=True)
        module = importlib.import_module(f"benchmarks.{name}")
        saved = sys.argv
        sys.argv = [name]
        try:
            module.main()
        except Exception as exc:  # keep going: one broken benchmark must not hide the others
            print(f"{name} failed: {exc!r}")
            failed.append(name)
        finally:
            sys.argv = saved
    from benchmarks import performance_report  # the goals table, from the files just written

    performance_report.main([])
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
