#!/usr/bin/env python3
"""Writes the seed corpora of the reader fuzz targets (tests/fuzz/corpus/decode_untrusted_*).

A handful of small valid files per format (every type, both byte orders, raw and compressed)
and broken ones (truncated header or data, wrong magic, zero/negative/huge dims, unsupported
types and encodings), each under 20 KB. Deterministic: rerunning gives the same bytes.

    tools/make_reader_corpus.py [corpus-root]   (default: tests/fuzz/corpus)
"""

import gzip
import json
import math
import os
import struct
import sys
import zlib

ROOT = sys.argv[1] if len(sys.argv) > 1 else os.path.join(
    os.path.dirname(__file__), "..", "tests", "fuzz", "corpus")

# type name -> (struct code, NIfTI datatype, NRRD type, MetaImage type, raw-JSON type)
TYPES = {
    "u8": ("B", 2, "uchar", "MET_UCHAR", "u8"),
    "i16": ("h", 4, "short", "MET_SHORT", "i16"),
    "u16": ("H", 512, "ushort", "MET_USHORT", "u16"),
    "i32": ("i", 8, "int", "MET_INT", "i32"),
    "f32": ("f", 16, "float", "MET_FLOAT", "f32"),
}


def samples(dims, type_name, big=False):
    """A smooth little volume of the given type, packed."""
    code = TYPES[type_name][0]
    nx, ny, nz = dims
    values = []
    for z in range(nz):
        for y in range(ny):
            for x in range(nx):
                s = 0.5 + 0.3 * math.sin(0.7 * x) * math.cos(0.5 * y) + 0.2 * math.sin(0.9 * z)
                if code == "f":
                    values.append(s * 100.0 - 20.0)
                elif code == "B":
                    values.append(int(s * 255) & 0xFF)
                elif code == "h":
                    values.append(int(s * 60000) - 30000)
                elif code == "H":
                    values.append(int(s * 65535) & 0xFFFF)
                else:
                    values.append(int(s * 4e9) - 2000000000)
    if code == "f" and values:
        values[0] = float("nan")  # non-finite samples are part of the contract
    return struct.pack((">" if big else "<") + code * len(values), *values)


def write(folder, name, data):
    path = os.path.join(ROOT, folder)
    os.makedirs(path, exist_ok=True)
    assert len(data) < 20000, (name, len(data))
    with open(os.path.join(path, name), "wb") as f:
        f.write(data)


def gz(data):
    # mtime=0 keeps the output deterministic.
    return gzip.compress(data, mtime=0)


# ---- NIfTI-1

def nifti_header(dims, datatype, big=False, slope=0.0, inter=0.0, pixdim=(1.0, 1.0, 1.0),
                 vox_offset=352.0, magic=b"n+1\0", rank=3, dim4=1):
    e = ">" if big else "<"
    h = bytearray(352)
    struct.pack_into(e + "i", h, 0, 348)
    struct.pack_into(e + "8h", h, 40, rank, dims[0], dims[1], dims[2], dim4, 1, 1, 1)
    struct.pack_into(e + "h", h, 70, datatype)
    struct.pack_into(e + "h", h, 72, 8 * struct.calcsize(
        {2: "B", 4: "h", 8: "i", 16: "f", 512: "H"}.get(datatype, "B")))
    struct.pack_into(e + "4f", h, 76, 1.0, *pixdim)
    struct.pack_into(e + "3f", h, 108, vox_offset, slope, inter)
    h[344:348] = magic
    return bytes(h)


def make_nifti():
    d = "decode_untrusted_nifti"
    dims = (7, 5, 3)
    for t, (_, code, _, _, _) in TYPES.items():
        write(d, f"valid_{t}_le.nii", nifti_header(dims, code) + samples(dims, t))
    write(d, "valid_i16_be_slope.nii",
          nifti_header(dims, 4, big=True, slope=2.5, inter=-10) + samples(dims, "i16", big=True))
    write(d, "valid_f32_be.nii", nifti_header(dims, 16, big=True) + samples(dims, "f32", big=True))
    write(d, "valid_u8.nii.gz", gz(nifti_header((16, 16, 8), 2, pixdim=(0.5, -0.5, float("nan")))
                                   + samples((16, 16, 8), "u8")))
    write(d, "valid_2d.nii", nifti_header((9, 4, 1), 512, rank=2) + samples((9, 4, 1), "u16"))
    write(d, "valid_4d_one_volume.nii",
          nifti_header(dims, 2, rank=4, dim4=1) + samples(dims, "u8"))
    good = nifti_header(dims, 2) + samples(dims, "u8")
    write(d, "bad_truncated_header.nii", good[:200])
    write(d, "bad_truncated_data.nii", good[:360])
    write(d, "bad_truncated_data.nii.gz", gz(good[:360]))
    write(d, "bad_cut_gzip_stream.nii.gz", gz(good)[:60])
    write(d, "bad_wrong_magic.nii", nifti_header(dims, 2, magic=b"xyz\0") + samples(dims, "u8"))
    write(d, "bad_pair_magic.hdr", nifti_header(dims, 2, magic=b"ni1\0"))
    write(d, "bad_zero_dim.nii", nifti_header((181, 217, 0), 2))
    write(d, "bad_negative_dim.nii", nifti_header((181, -217, 5), 2))
    write(d, "bad_huge_dims.nii", nifti_header((32767, 32767, 32767), 8))
    write(d, "bad_huge_dims.nii.gz", gz(nifti_header((32767, 32767, 2000), 16) + bytes(4096)))
    write(d, "bad_float64.nii", nifti_header(dims, 64) + bytes(8 * 105))
    write(d, "bad_vox_offset.nii", nifti_header(dims, 2, vox_offset=1e30) + samples(dims, "u8"))
    write(d, "bad_dim4.nii", nifti_header(dims, 2, rank=4, dim4=3) + samples(dims, "u8") * 3)
    write(d, "bad_nifti2_sizeof_hdr.nii", b"\x00\x00\x02\x1c" + good[4:])
    write(d, "bad_sizeof_hdr.nii", b"\x01\x02\x03\x04" + good[4:])


# ---- NRRD

def nrrd(t, dims, encoding="raw", big=False, extra="", data=None):
    body = samples(dims, t, big) if data is None else data
    if encoding in ("gzip", "gz"):
        body = gz(body)
    header = (f"NRRD0004\n# seed\ntype: {TYPES[t][2]}\ndimension: 3\n"
              f"sizes: {dims[0]} {dims[1]} {dims[2]}\n"
              f"endian: {'big' if big else 'little'}\nencoding: {encoding}\n{extra}\n")
    return header.encode() + body


def make_nrrd():
    d = "decode_untrusted_nrrd"
    dims = (6, 5, 4)
    for t in TYPES:
        write(d, f"valid_{t}_raw.nrrd", nrrd(t, dims, extra="spacings: 0.5 1 2\n"))
    write(d, "valid_i16_big_gzip.nrrd", nrrd("i16", dims, "gzip", big=True))
    write(d, "valid_f32_gz_directions.nrrd",
          nrrd("f32", dims, "gz", extra="space: RAS\nspace directions: (0.5,0,0) (0,0.5,0) "
               "(0,0,-1.2)\n"))
    write(d, "valid_byte_skip_end.nrrd",
          nrrd("u16", dims, extra="byte skip: -1\n", data=b"junk" + samples(dims, "u16")))
    write(d, "valid_line_skip.nrrd",
          nrrd("u8", dims, extra="line skip: 1\n", data=b"a line\n" + samples(dims, "u8")))
    write(d, "valid_2d.nrrd",
          b"NRRD0005\ntype: uint8_t\ndimension: 2\nsizes: 8 3\nencoding: raw\n\n" + bytes(24))
    write(d, "bad_magic.nrrd", b"NRRX0004\ntype: uchar\ndimension: 3\nsizes: 1 1 1\n"
          b"encoding: raw\n\n\x00")
    write(d, "bad_ascii_encoding.nrrd", nrrd("u8", dims, "ascii", data=b"1 2 3\n"))
    write(d, "bad_bzip2_encoding.nrrd", nrrd("u8", dims, "bzip2", data=b"BZh9"))
    write(d, "bad_truncated_data.nrrd", nrrd("u16", dims, data=samples(dims, "u16")[:50]))
    write(d, "bad_truncated_gzip.nrrd", nrrd("u16", dims, "gzip", data=samples(dims, "u16")[:50]))
    write(d, "bad_detached.nhdr", b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\n"
          b"encoding: raw\ndata file: /dev/zero\n")
    write(d, "bad_no_blank_line.nrrd", b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\n"
          b"encoding: raw\n")
    write(d, "bad_zero_size.nrrd", nrrd("u8", (0, 5, 4), data=b""))
    write(d, "bad_overflow_sizes.nrrd",
          b"NRRD0004\ntype: int\ndimension: 3\nsizes: 4194304 4194304 4194304\n"
          b"encoding: raw\n\n" + bytes(64))
    write(d, "bad_double.nrrd", b"NRRD0004\ntype: double\ndimension: 3\nsizes: 1 1 1\n"
          b"encoding: raw\n\n" + bytes(8))
    write(d, "bad_directions.nrrd", nrrd("u8", dims, extra="space directions: (1,0 (0,1,0)\n"))


# ---- MetaImage

def mha(t, dims, msb=False, compressed=False, extra="", data=None):
    body = samples(dims, t, msb) if data is None else data
    header = (f"ObjectType = Image\nNDims = 3\nDimSize = {dims[0]} {dims[1]} {dims[2]}\n"
              f"ElementSpacing = 0.5 0.5 1.5\nBinaryData = True\n"
              f"BinaryDataByteOrderMSB = {'True' if msb else 'False'}\n")
    if compressed:
        body = zlib.compress(body)
        header += f"CompressedData = True\nCompressedDataSize = {len(body)}\n"
    header += extra + f"ElementType = {TYPES[t][3]}\nElementDataFile = LOCAL\n"
    return header.encode() + body


def make_metaimage():
    d = "decode_untrusted_metaimage"
    dims = (6, 5, 4)
    for t in TYPES:
        write(d, f"valid_{t}.mha", mha(t, dims))
    write(d, "valid_i32_msb.mha", mha("i32", dims, msb=True))
    write(d, "valid_f32_zlib.mha", mha("f32", dims, compressed=True))
    write(d, "valid_u16_msb_zlib.mha", mha("u16", dims, msb=True, compressed=True))
    write(d, "valid_element_size.mha",
          b"NDims = 3\nDimSize = 2 2 2\nElementSize = 1 2 3\nElementType = MET_UCHAR\n"
          b"ElementByteOrderMSB = False\nElementDataFile = LOCAL\n" + bytes(8))
    write(d, "bad_double.mha", b"NDims = 3\nDimSize = 2 2 2\nElementType = MET_DOUBLE\n"
          b"ElementDataFile = LOCAL\n" + bytes(64))
    write(d, "bad_truncated.mha", mha("u16", dims, data=samples(dims, "u16")[:33]))
    write(d, "bad_truncated_zlib.mha", mha("u16", dims, compressed=True)[:-40])
    write(d, "bad_not_zlib.mha", mha("u8", dims, compressed=False,
                                     extra="CompressedData = True\n"))
    write(d, "bad_detached.mhd", b"NDims = 3\nDimSize = 2 2 2\nElementType = MET_UCHAR\n"
          b"ElementDataFile = /dev/zero\n")
    write(d, "bad_ndims.mha", b"NDims = 5\nDimSize = 1 1 1 1 1\nElementType = MET_UCHAR\n"
          b"ElementDataFile = LOCAL\n\x00")
    write(d, "bad_negative_dim.mha", b"NDims = 3\nDimSize = 2 -2 2\nElementType = MET_UCHAR\n"
          b"ElementDataFile = LOCAL\n")
    write(d, "bad_huge_dims.mha", b"NDims = 3\nDimSize = 1048576 1048576 1048576\n"
          b"ElementType = MET_INT\nElementDataFile = LOCAL\n" + bytes(16))
    write(d, "bad_binary_garbage.mha", bytes(range(256)))
    write(d, "bad_channels.mha", b"NDims = 3\nDimSize = 2 2 2\nElementNumberOfChannels = 3\n"
          b"ElementType = MET_UCHAR\nElementDataFile = LOCAL\n" + bytes(24))


# ---- raw + JSON: sidecar, NUL, raw bytes

def make_raw_json():
    d = "decode_untrusted_raw_json"
    dims = [6, 5, 4]

    def case(name, sidecar, raw):
        text = sidecar if isinstance(sidecar, str) else json.dumps(sidecar)
        write(d, name, text.encode() + b"\0" + raw)

    for t in TYPES:
        case(f"valid_{t}.bin", {"dims": dims, "type": t, "spacing": [0.5, 1, 2]},
             samples(dims, t))
    case("valid_i16_big_offset.bin",
         {"dims": dims, "type": "i16", "endian": "big", "offset": 5, "data": "x.raw",
          "slope": 0.5, "intercept": -3, "comment": {"ignored": [1, 2, 3]}},
         b"HDR!!" + samples(dims, "i16", big=True))
    case("valid_2d.bin", {"dims": [4, 4], "type": "uint8"}, bytes(16))
    case("bad_missing_dims.bin", {"type": "u8"}, bytes(8))
    case("bad_missing_type.bin", {"dims": dims}, bytes(120))
    case("bad_zero_dims.bin", {"dims": [4, 0, 4], "type": "u8"}, b"")
    case("bad_negative_dims.bin", {"dims": [4, 4, -4], "type": "u8"}, b"")
    case("bad_huge_dims.bin", {"dims": [1048576, 1048576, 1048576], "type": "i32"}, bytes(64))
    case("bad_overflow_dims.bin",
         '{"dims": [18446744073709551615, 18446744073709551615, 2], "type": "u8"}', b"")
    case("bad_truncated.bin", {"dims": dims, "type": "u16"}, bytes(100))
    case("bad_type.bin", {"dims": dims, "type": "f64"}, bytes(960))
    case("bad_json.bin", '{"dims": [6, 5', b"")
    case("bad_not_object.bin", "[6, 5, 4]", b"")
    case("bad_float_dims.bin", {"dims": [6.5, 5, 4], "type": "u8"}, bytes(130))
    case("bad_endian.bin", {"dims": dims, "type": "u8", "endian": "pdp"}, bytes(120))
    case("bad_deep_nesting.bin", "[" * 2000 + "]" * 2000, b"")


def main():
    # The folders hold only generated seeds: start clean so renamed cases leave nothing stale.
    for folder in ("decode_untrusted_nifti", "decode_untrusted_nrrd",
                   "decode_untrusted_metaimage", "decode_untrusted_raw_json"):
        path = os.path.join(ROOT, folder)
        if os.path.isdir(path):
            for name in os.listdir(path):
                os.remove(os.path.join(path, name))
    make_nifti()
    make_nrrd()
    make_metaimage()
    make_raw_json()


if __name__ == "__main__":
    main()
