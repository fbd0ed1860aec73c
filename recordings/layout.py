"""Names and version of the store layout shared by the writer and the reader (see README.md)."""

#: Value of the root attribute ``format``; identifies a vtinsert dataset store.
FORMAT = "vtinsert.recordings"
#: Layout version; a reader refuses stores of another version.
FORMAT_VERSION = 1
#: Group holding one array per sample key, shape (capacity, *sample_shape), chunked 1 along axis 0.
DATA_GROUP = "data"
#: Group holding the rejected-samples log: ``reason`` and ``record`` (JSON), one entry per rejection.
REJECTED_GROUP = "rejected"
REJECTED_KEYS = ("reason", "record")
#: Root attribute: number of complete samples; only samples [0, committed) are data.
COMMITTED = "committed"
#: Root attribute: number of complete rejected-log entries.
REJECTED_COMMITTED = "rejected_committed"
