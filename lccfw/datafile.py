"""``lccfw.datafile``: a stable import path. Its names now live in :mod:`lccfw.core.datafile`
(docs/layout.md); they are re-exported here unchanged, so code written against this path keeps
working. Nothing inside lccfw imports this module."""

from lccfw.core.datafile import (
    FORMAT,
    RECORDS,
    DataError,
    decode_document,
    encode_document,
    from_data,
    read_npz,
    to_data,
)

__all__ = ["DataError", "FORMAT", "to_data", "from_data", "encode_document", "decode_document", "read_npz", "RECORDS"]
