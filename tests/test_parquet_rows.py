"""A streamed run's Parquet file, written block by block from the sink's reused buffers, is the file pyarrow
writes of the whole columns at once (the same row groups), and reads back as the rows the loop gave, bit for
bit: NaN, -0.0, infinities, subnormals, the time axis k * step."""
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from orchestrator.observer import sink
from orchestrator.observer.sink import ParquetRows, Stream


def signals(n):
    rng = np.random.default_rng(29)
    values = np.column_stack([rng.normal(size=n) * 10.0 ** rng.integers(-300, 300, n), rng.normal(size=n),
                              np.arange(n, dtype=float)])
    values[[3, 17, 9001, n - 1], 0] = [np.nan, -0.0, np.inf, 5e-324]
    values[12345, 1] = -np.inf
    return values


@pytest.mark.parametrize("every", [1, 7])
@pytest.mark.parametrize("where", ["thread", "inline"])
def test_the_streamed_parquet_file_is_pyarrows_file_of_the_whole_columns(tmp_path, monkeypatch, every, where):
    monkeypatch.setattr(sink, "background", sink.InBackground if where == "thread" else sink.Inline)
    n, step = 3 * Stream.BLOCK + 4321, 1e-4
    given = signals(n)
    names = ["time", "e", "z", "u_p", "count"]
    stream = Stream(n, 3, step, [("e", 0), ("z", None), ("u_p", 1), ("count", 2)], every, {"e": 0, "u_p": 1},
                    {"count": 2}, [("u_p", 1)], ParquetRows(tmp_path / "streamed.parquet", names, "run-id"))
    k = 0
    while k < n:                              # the loop: fill buffer(), commit it
        buf = stream.buffer()
        m = min(len(buf), n - k)
        buf[:m] = given[k:k + m]
        stream.commit(m)
        k += m
    stream.close()

    kept = np.arange(0, n, every)
    columns = [kept * step, given[kept, 0], np.zeros(len(kept)), given[kept, 1], given[kept, 2]]
    # the row groups: the sink's writes of CHUNK steps each, a group closed at the first write that
    # reaches ParquetRows.GROUP rows
    per_write = -(-Stream.CHUNK // every)
    group = -(-ParquetRows.GROUP // per_write) * per_write if every == 1 else None
    streamed = pq.ParquetFile(tmp_path / "streamed.parquet")
    sizes = [streamed.metadata.row_group(i).num_rows for i in range(streamed.metadata.num_row_groups)]
    if group is not None:
        assert sizes[:-1] == [group] * (len(sizes) - 1) and sum(sizes) == len(kept)
    schema = pa.schema([(name, pa.float64()) for name in names], metadata={"rdob.run_id": "run-id"})
    with pq.ParquetWriter(tmp_path / "whole.parquet", schema, use_dictionary=False) as whole:
        start = 0
        for size in sizes:
            whole.write_table(pa.table([pa.array(c[start:start + size]) for c in columns], schema=schema))
            start += size
    assert (tmp_path / "streamed.parquet").read_bytes() == (tmp_path / "whole.parquet").read_bytes()
    table = streamed.read()
    for name, column in zip(names, columns):
        np.testing.assert_array_equal(table.column(name).to_numpy().view(np.uint64), column.view(np.uint64))
