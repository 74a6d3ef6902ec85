"""The streamed sink takes each block in a thread while the loop fills the other (or, on a busy machine, in the
loop's thread): what it keeps and writes is the rows it was given, in order, and a failed write surfaces once in
the loop's thread."""
import errno

import numpy as np
import pytest

from orchestrator.observer import sink
from orchestrator.observer.sink import Stream


@pytest.fixture(params=["thread", "inline"])
def where(request, monkeypatch):
    """Both ways a Stream takes its blocks, whatever the machine's load (sink.background)."""
    monkeypatch.setattr(sink, "background", sink.InBackground if request.param == "thread" else sink.Inline)
    return request.param


class Kept:
    """A RowWriter keeping what it is given; ``fail_at``: the write (1, 2, ...) that raises ENOSPC."""

    def __init__(self, fail_at=None):
        self.blocks, self.closed, self.fail_at = [], False, fail_at

    def write(self, rows):
        if len(self.blocks) + 1 == self.fail_at:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.blocks.append(np.array(rows))

    def close(self):
        self.closed = True


def feed(stream, signals):
    """The loop's two calls: fill buffer() with the next rows of ``signals``, commit them."""
    k = 0
    while k < len(signals):
        buf = stream.buffer()
        m = min(len(buf), len(signals) - k)
        buf[:m] = signals[k:k + m]
        stream.commit(m)
        k += m


def make(n, rows, every=1):
    # slots: 0 e, 1 u_p (V), 2 a counter; columns e, nothing (None: 0), u_p
    return Stream(n, 3, 1e-4, [("e", 0), ("z", None), ("u_p", 1)], every, {"e": 0, "u_p": 1},
                  {"count": 2}, [("u_p", 1)], rows)


@pytest.mark.parametrize("every", [1, 7])
def test_what_the_stream_keeps_and_writes_is_what_it_was_given(every, where):
    n = 2 * Stream.BLOCK + 4321
    rng = np.random.default_rng(5)
    signals = np.column_stack([rng.normal(size=n), rng.normal(size=n), np.arange(n, dtype=float)])
    signals[12345, 1] = -9.0                             # the largest |u_p|, a negative one
    rows = Kept()
    stream = make(n, rows, every)
    feed(stream, signals)
    stream.close()
    assert rows.closed and stream.count == n
    kept = stream.metric_signals()
    np.testing.assert_array_equal(kept["e"], signals[:, 0])
    np.testing.assert_array_equal(kept["u_p"], signals[:, 1])
    assert stream.last == {"count": n - 1.0}
    assert stream.largest_voltage() == {"signal": "u_p", "value_v": -9.0, "time_s": 12345 * 1e-4}
    written = np.concatenate(rows.blocks)
    k = np.arange(0, n, every)
    np.testing.assert_array_equal(written, np.column_stack([k * 1e-4, signals[k, 0], np.zeros(len(k)),
                                                            signals[k, 1]]))
    assert stream.written == len(k)
    assert all(len(b) <= Stream.CHUNK for b in rows.blocks)   # each CHUNK steps' rows, one write


def test_a_failed_write_is_raised_once_in_the_loops_thread_and_the_file_still_closed(where):
    n = 3 * Stream.BLOCK
    rows = Kept(fail_at=2)
    stream = make(n, rows)
    with pytest.raises(OSError) as raised:
        feed(stream, np.ones((n, 3)))
    assert raised.value.errno == errno.ENOSPC
    stream.close()                                       # no second exception
    assert rows.closed and len(rows.blocks) == 1
