#!/usr/bin/env python3
"""Source files over 600 lines and functions over 80 lines (tests left out), longest first.

    scripts/long-functions.py [--check]

With --check it exits with status 1 when anything is listed (a test runs it so).

The layout's rule: no non-test source file over about 600 lines and no function over about
80 without a reason written above it: a `// Kept whole: ...` comment among the lines above the
`fn` (its doc comment and attributes) says why, and the function is not listed. Functions are
found by a brace counter, good enough for rustfmt-formatted code; a test module starts at the
file's first `#[cfg(test)]`.
"""
import pathlib
import re
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
FN = re.compile(r"\s*(pub(\([a-z]+\))? )?(const )?(async )?fn (\w+)")


def sources():
    out = subprocess.run(["git", "ls-files", "*.rs"], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout.split()
    return [f for f in out if "/tests/" not in f and not f.startswith("tests/")]


def has_reason(lines, fn_line):
    """A `// Kept whole:` comment in the block of comments and attributes above the fn."""
    k = fn_line - 1
    while k >= 0 and lines[k].strip().startswith(("//", "#[")):
        if lines[k].strip().startswith("// Kept whole:"):
            return True
        k -= 1
    return False


def long_items(path):
    lines = (ROOT / path).read_text().split("\n")
    end = next((i for i, l in enumerate(lines) if l.startswith("#[cfg(test)]")), len(lines))
    if end > 600:
        yield end, f"{path}: {end} lines"
    i = 0
    while i < end:
        m = FN.match(lines[i])
        if not m or lines[i].rstrip().endswith(";"):
            i += 1
            continue
        depth, started, j = 0, False, i
        while j < len(lines):
            depth += lines[j].count("{") - lines[j].count("}")
            started |= "{" in lines[j]
            if started and depth <= 0:
                break
            j += 1
        if j - i + 1 > 80 and not has_reason(lines, i):
            yield j - i + 1, f"{path}:{i + 1} {m.group(5)}: {j - i + 1} lines"
        i = j + 1


def main():
    found = sorted((item for f in sources() for item in long_items(f)), reverse=True)
    for _, text in found:
        print(text)
    print(f"{len(found)} over the limits")
    if "--check" in sys.argv[1:] and found:
        sys.exit(1)


if __name__ == "__main__":
    main()
