"""Byte-identical safetensors files for the fixture tools.

safetensors' own save_file writes the header from a hash map, in a different order each run;
save_sorted writes the same format (u64 little-endian header size, JSON header padded with
spaces to 8 bytes, then the little-endian data) with sorted header keys and the tensors in
name order, so a regenerated fixture is byte for byte the committed one.
"""

import json
import struct

import numpy as np

DTYPES = {
    np.dtype(np.float32): "F32",
    np.dtype(np.uint8): "U8",
    np.dtype(np.int16): "I16",
    np.dtype(np.int32): "I32",
    np.dtype(np.int64): "I64",
}


def save_sorted(arrays, path, metadata):
    """Write `arrays` (name -> numpy array) and `metadata` (str -> str) to `path`."""
    header, blobs, offset = {"__metadata__": dict(sorted(metadata.items()))}, [], 0
    for k in sorted(arrays):
        v = np.ascontiguousarray(arrays[k])
        data = v.astype(v.dtype.newbyteorder("<"), copy=False).tobytes(order="C")
        header[k] = {"dtype": DTYPES[v.dtype], "shape": list(v.shape),
                     "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(text)))
        f.write(text)
        for b in blobs:
            f.write(b)
