#!/usr/bin/env python3
"""The `.npy` fixtures of data/tests/independent_references.rs, written by numpy itself.

docs/scans-and-preprocessing.md promises that `numpy.load` reads the sample files of the
preprocessing pipeline,
and the project owns its `.npy` reader and writer (data/src/io/npy.rs). Tested only against
each other, a reader and writer can agree on a format numpy does not; these fixtures check
both directions against numpy:

- numpy -> imface: this script writes the fixtures below with `numpy.save`; the Rust tests
  read each accepted one with `imface_data::io::npy::read_npy` to exactly the values written
  here (bit for bit), check that `npy_bytes` of the same values is byte-identical to numpy's
  file, and check that the reader refuses the others with an error naming the file.
- imface -> numpy: `written_by_imface.npy` is written by the project's writer (the ignored
  test `regenerate_written_by_imface`, run once with
  `cargo test -p imface-data --test independent_references -- --ignored regenerate`); this
  script loads it with `numpy.load` and asserts its dtype, order, shape and values. The Rust
  tests check that the committed file is still exactly what the writer produces.

Run from anywhere, with numpy installed (`pip install numpy`):

    python3 scripts/npy-fixtures.py

The outputs are committed: rerun it only to change the fixtures, then commit the files it
rewrote. The values here and in the Rust test must be changed together.
"""

import pathlib

import numpy as np

OUT = pathlib.Path(__file__).resolve().parent.parent / "data" / "tests" / "fixtures" / "npy"


def f32(bits):
    """A float32 from its IEEE-754 bit pattern: the values are exact, not decimal-rounded."""
    return np.array([bits], dtype="<u4").view("<f4")[0]


def main():
    OUT.mkdir(parents=True, exist_ok=True)

    # Accepted by the project's reader: 2-D, little-endian float32, C order.
    accepted = {
        # -0.0, the subnormal nearest 1e-38, the float32 nearest 3.4e38 (close to f32::MAX),
        # then 1.5, -0.1 and 7.0.
        "f32_3x2.npy": np.array(
            [
                [f32(0x80000000), f32(0x006CE3EE)],
                [f32(0x7F7FC99E), f32(0x3FC00000)],
                [f32(0xBDCCCCCD), f32(0x40E00000)],
            ],
            dtype="<f4",
        ),
        # No rows: the shape alone says how many columns.
        "f32_0x7.npy": np.zeros((0, 7), dtype="<f4"),
        # -1.0, -0.75, ..., 1.75 row by row (exact in float32).
        "f32_2x6.npy": (np.arange(12, dtype="<f4") * 0.25 - 1.0).reshape(2, 6),
        # The float32 nearest pi.
        "f32_1x1.npy": np.array([[f32(0x40490FDB)]], dtype="<f4"),
    }
    # Refused by the project's reader (it reads `<f4`, C order, 2-D only).
    refused = {
        "f64_2x2.npy": np.array([[1.0, 2.0], [3.0, 4.0]], dtype="<f8"),
        "f32_fortran_2x3.npy": np.asfortranarray(
            np.arange(6, dtype="<f4").reshape(2, 3)
        ),
        "f32_big_endian_2x2.npy": np.array([[1.0, 2.0], [3.0, 4.0]], dtype=">f4"),
        "f32_1d_3.npy": np.array([1.0, 2.0, 3.0], dtype="<f4"),
        "f32_3d_2x2x2.npy": np.zeros((2, 2, 2), dtype="<f4"),
    }
    assert refused["f32_fortran_2x3.npy"].flags.f_contiguous
    assert not refused["f32_fortran_2x3.npy"].flags.c_contiguous
    for name, array in {**accepted, **refused}.items():
        np.save(OUT / name, array, allow_pickle=False)
        back = np.load(OUT / name, allow_pickle=False)
        assert back.dtype == array.dtype and back.shape == array.shape, name
        assert back.tobytes() == array.tobytes(), name
        print(f"wrote {OUT / name}: {array.dtype.str} {array.shape}")

    # The other direction: a file the project's writer produced.
    ours = OUT / "written_by_imface.npy"
    if not ours.exists():
        raise SystemExit(
            f"{ours} is missing: run `cargo test -p imface-data --test independent_references"
            " -- --ignored regenerate` first"
        )
    with open(ours, "rb") as f:
        major, minor = np.lib.format.read_magic(f)
        shape, fortran_order, dtype = np.lib.format.read_array_header_1_0(f)
    assert (major, minor) == (1, 0), (major, minor)
    assert (shape, fortran_order, dtype.str) == ((2, 3), False, "<f4"), (
        shape,
        fortran_order,
        dtype,
    )
    loaded = np.load(ours, allow_pickle=False)
    # 0.5, -0.0, the subnormal nearest 1e-38; the float32 nearest 3.4e38, -1.5, 7.0:
    # WRITTEN_BY_IMFACE in the Rust test.
    want_bits = np.array(
        [[0x3F000000, 0x80000000, 0x006CE3EE], [0x7F7FC99E, 0xBFC00000, 0x40E00000]],
        dtype="<u4",
    )
    assert np.array_equal(loaded.view("<u4"), want_bits), loaded
    print(f"numpy.load read {ours}: {loaded.dtype.str} {loaded.shape}, values as written")


if __name__ == "__main__":
    main()
