"""`warp-kelvin bench` console output: a header with units, the thread count, aligned rows."""

import os
import re

from warp_kelvin.apps.cli import main


def test_bench_prints_an_aligned_table_with_units_and_threads(capsys):
    assert main(["bench", "--quick", "--workload", "field,dynamic",
                 "--backend", "numpy,warp-cpu,warp-cpu-threads"]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.strip()]
    header = next(i for i, line in enumerate(lines) if line.startswith("workload"))
    names = lines[header].split()
    assert "(ms)" in names and "evals/s" in names and "threads" in names
    rows = [line for line in lines[header + 2:] if re.match(r"(field|dynamic) ", line)]
    assert len(rows) >= 5
    # Every row ends its columns where the header does (right-aligned numbers line up).
    ends = [m.end() for m in re.finditer(r"\S+", lines[header]) if m.group() not in ("median", "G")]
    for row in rows:
        row_ends = [m.end() for m in re.finditer(r"\S+", row)]
        assert row_ends[-5:] == ends[-5:], (row, lines[header])
    threads_column = names.index("threads")
    for row in rows:
        cells = row.split()
        expected = os.cpu_count() if cells[1] == "warp-cpu-threads" else 1
        assert int(cells[threads_column]) == expected
