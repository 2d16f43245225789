//! Splat PLY files: INRIA 3DGS's layout checked as literal header text and
//! raw bytes at hand-computed offsets (a round trip through our own reader
//! cannot catch a naming or ordering error), files other tools write
//! (shuffled and extra properties, other types and elements), every refusal
//! with its message, and SuperSplat's compressed PLY from hand-packed words.

use std::f32::consts::FRAC_1_SQRT_2;
use std::path::Path;

use splatting_tapir::splat::ply::{decode_ply, encode_ply, read_ply, write_ply};
use splatting_tapir::splat::{HostSplats, SH_C0};

/// One element of a hand-written PLY file: (type, name) per property, and
/// the rows (every value as f64, written in its property's type).
struct Element {
    name: &'static str,
    properties: Vec<(&'static str, String)>,
    rows: Vec<Vec<f64>>,
}

impl Element {
    fn new(name: &'static str, properties: &[(&'static str, &str)], rows: Vec<Vec<f64>>) -> Self {
        Self {
            name,
            properties: properties
                .iter()
                .map(|&(t, n)| (t, n.to_string()))
                .collect(),
            rows,
        }
    }
}

/// A binary little-endian PLY file written independently of the library.
fn ply_file(elements: &[Element]) -> Vec<u8> {
    let mut out = String::from("ply\nformat binary_little_endian 1.0\ncomment hand-written\n");
    for e in elements {
        out.push_str(&format!("element {} {}\n", e.name, e.rows.len()));
        for (t, n) in &e.properties {
            out.push_str(&format!("property {t} {n}\n"));
        }
    }
    out.push_str("end_header\n");
    let mut bytes = out.into_bytes();
    for e in elements {
        for row in &e.rows {
            assert_eq!(row.len(), e.properties.len(), "element {}", e.name);
            for (&v, (t, _)) in row.iter().zip(&e.properties) {
                match *t {
                    "float" | "float32" => bytes.extend((v as f32).to_le_bytes()),
                    "double" => bytes.extend(v.to_le_bytes()),
                    "uchar" => bytes.push(v as u8),
                    "ushort" => bytes.extend((v as u16).to_le_bytes()),
                    "uint" => bytes.extend((v as u32).to_le_bytes()),
                    "int" => bytes.extend((v as i32).to_le_bytes()),
                    other => panic!("type {other}"),
                }
            }
        }
    }
    bytes
}

/// Splats with every value distinct, and a few special ones (a NaN with a
/// payload, -0, infinity, a subnormal) that must survive bit for bit.
fn distinct_splats(n: usize, sh_degree: usize) -> HostSplats {
    let mut count = 0u32;
    let mut next = || {
        count += 1;
        count as f32 * 0.173 - 5.0
    };
    let k = (sh_degree + 1) * (sh_degree + 1);
    let mut s = HostSplats {
        sh_degree,
        ..Default::default()
    };
    for _ in 0..n {
        s.means.push([next(), next(), next()]);
        s.log_scales.push([next(), next(), next()]);
        s.quats.push([next(), next(), next(), next()]);
        s.opacity_logits.push(next());
        for _ in 0..3 * k {
            s.sh.push(next());
        }
    }
    s.means[0][1] = f32::from_bits(0x7fc0_1234);
    s.opacity_logits[0] = -0.0;
    s.log_scales[0][2] = f32::NEG_INFINITY;
    s.quats[0][3] = f32::from_bits(1);
    s
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn assert_bit_equal(got: &HostSplats, want: &HostSplats) {
    assert_eq!(got.sh_degree, want.sh_degree);
    assert_eq!(
        bits(got.means.as_flattened()),
        bits(want.means.as_flattened())
    );
    assert_eq!(
        bits(got.log_scales.as_flattened()),
        bits(want.log_scales.as_flattened())
    );
    assert_eq!(
        bits(got.quats.as_flattened()),
        bits(want.quats.as_flattened())
    );
    assert_eq!(bits(&got.opacity_logits), bits(&want.opacity_logits));
    assert_eq!(bits(&got.sh), bits(&want.sh));
}

/// Where the data starts: right after the `end_header` line.
fn header_len(bytes: &[u8]) -> usize {
    let end = b"end_header\n";
    bytes
        .windows(end.len())
        .position(|w| w == end)
        .expect("end_header")
        + end.len()
}

/// The f32 at byte `offset`.
fn f32_at(bytes: &[u8], offset: usize) -> f32 {
    f32::from_le_bytes(bytes[offset..offset + 4].try_into().unwrap())
}

/// The error `decode_ply` gives for `bytes`, labelled `splats.ply`.
fn decode_error(bytes: &[u8]) -> String {
    match decode_ply(bytes, Path::new("splats.ply")) {
        Ok(s) => panic!("decoded {} splats, an error expected", s.len()),
        Err(e) => e.to_string(),
    }
}

/// The (type, name) list of the INRIA vertex element at `sh_degree`, as
/// this test (not the library) spells it.
fn inria_properties(sh_degree: usize, skip: &str) -> Vec<(&'static str, String)> {
    let rest = 3 * ((sh_degree + 1) * (sh_degree + 1) - 1);
    let names = [
        "x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2",
    ]
    .into_iter()
    .map(String::from)
    .chain((0..rest).map(|i| format!("f_rest_{i}")))
    .chain(
        [
            "opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3",
        ]
        .into_iter()
        .map(String::from),
    );
    names.filter(|n| n != skip).map(|n| ("float", n)).collect()
}

/// An INRIA file of `n` rows of zeros (lacking property `skip`).
fn inria_zeros(n: usize, sh_degree: usize, skip: &str) -> Vec<u8> {
    let properties = inria_properties(sh_degree, skip);
    let rows = vec![vec![0.0; properties.len()]; n];
    ply_file(&[Element {
        name: "vertex",
        properties,
        rows,
    }])
}

#[test]
fn round_trip_is_bit_exact_at_every_degree() {
    let dir = tempfile::tempdir().unwrap();
    for degree in 0..=3 {
        let splats = distinct_splats(5, degree);
        let path = dir.path().join(format!("splats{degree}.ply"));
        write_ply(&path, &splats).unwrap();
        let back = read_ply(&path).unwrap();
        assert_bit_equal(&back, &splats);
        assert_eq!(std::fs::read(&path).unwrap(), encode_ply(&splats));
    }
    // No splats at all is a valid file too.
    let empty = HostSplats::default();
    assert_bit_equal(
        &decode_ply(&encode_ply(&empty), Path::new("empty.ply")).unwrap(),
        &empty,
    );
}

#[test]
fn degree_one_header_is_inria_layout_verbatim() {
    let bytes = encode_ply(&distinct_splats(2, 1));
    let header = "ply\n\
        format binary_little_endian 1.0\n\
        element vertex 2\n\
        property float x\n\
        property float y\n\
        property float z\n\
        property float nx\n\
        property float ny\n\
        property float nz\n\
        property float f_dc_0\n\
        property float f_dc_1\n\
        property float f_dc_2\n\
        property float f_rest_0\n\
        property float f_rest_1\n\
        property float f_rest_2\n\
        property float f_rest_3\n\
        property float f_rest_4\n\
        property float f_rest_5\n\
        property float f_rest_6\n\
        property float f_rest_7\n\
        property float f_rest_8\n\
        property float opacity\n\
        property float scale_0\n\
        property float scale_1\n\
        property float scale_2\n\
        property float rot_0\n\
        property float rot_1\n\
        property float rot_2\n\
        property float rot_3\n\
        end_header\n";
    assert_eq!(std::str::from_utf8(&bytes[..header.len()]).unwrap(), header);
    // 26 floats per row: 3 + 3 + 3 + 9 + 1 + 3 + 4.
    assert_eq!(bytes.len(), header.len() + 2 * 26 * 4);
    // Degree 0 has no f_rest at all.
    let d0 = encode_ply(&distinct_splats(1, 0));
    let d0_header = std::str::from_utf8(&d0[..header_len(&d0)]).unwrap();
    assert!(!d0_header.contains("f_rest"), "{d0_header}");
    assert!(
        d0_header.contains("property float f_dc_2\nproperty float opacity\n"),
        "{d0_header}"
    );
}

#[test]
fn rest_coefficients_are_channel_major_at_hand_computed_offsets() {
    // Degree 2: K = 9 coefficients per channel, 8 of them in f_rest per
    // channel; 41 floats per row (3 + 3 + 3 + 24 + 1 + 3 + 4).
    let n = 2;
    let k = 9;
    let mut splats = distinct_splats(n, 2);
    for s in 0..n {
        for coeff in 0..k {
            for c in 0..3 {
                splats.sh[(s * k + coeff) * 3 + c] = (1000 * s + 10 * coeff + c) as f32;
            }
        }
    }
    let bytes = encode_ply(&splats);
    let data = header_len(&bytes);
    let at = |splat: usize, float: usize| f32_at(&bytes, data + (splat * 41 + float) * 4);
    // Normals are floats 3..6, all 0.
    assert_eq!([at(1, 3), at(1, 4), at(1, 5)], [0.0; 3]);
    // f_dc_2 (float 8) is coefficient 0 of blue.
    assert_eq!(at(1, 8), 1002.0);
    // f_rest_0 (float 9) is coefficient 1 of red.
    assert_eq!(at(0, 9), 10.0);
    // f_rest_1 (float 10) is coefficient 2 of red, not coefficient 1 of green.
    assert_eq!(at(0, 10), 20.0);
    // f_rest_7 (float 16) is the last red one, coefficient 8; f_rest_8
    // (float 17) the first green one, coefficient 1.
    assert_eq!(at(0, 16), 80.0);
    assert_eq!(at(0, 17), 11.0);
    // Green coefficient 8: f_rest_{1 * 8 + 7} = f_rest_15, float 24.
    assert_eq!(at(1, 24), 1081.0);
    // Blue coefficient 3: f_rest_{2 * 8 + 2} = f_rest_18, float 27.
    assert_eq!(at(1, 27), 1032.0);
    // Then opacity (float 33), scale_0..2 (34..37), rot_0..3 = w, x, y, z (37..41).
    assert_eq!(at(1, 33).to_bits(), splats.opacity_logits[1].to_bits());
    assert_eq!(at(1, 34), splats.log_scales[1][0]);
    assert_eq!(at(1, 36), splats.log_scales[1][2]);
    assert_eq!(at(1, 37), splats.quats[1][0]);
    assert_eq!(at(1, 40), splats.quats[1][3]);
    assert_eq!(bytes.len(), data + n * 41 * 4);
}

/// Value of canonical property `name` of splat `s` in the shuffled file.
fn shuffled_value(name: &str, s: usize) -> f64 {
    let canonical = [
        "x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "f_rest_0", "f_rest_1", "f_rest_2",
        "f_rest_3", "f_rest_4", "f_rest_5", "f_rest_6", "f_rest_7", "f_rest_8", "opacity",
        "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3",
    ];
    match canonical.iter().position(|&c| c == name) {
        // Exact in f32: multiples of 0.5 below 2^23.
        Some(i) => (s * 32 + i) as f64 * 0.5 - 7.0,
        None => 200.0 + s as f64,
    }
}

#[test]
fn reads_shuffled_properties_other_types_and_elements() {
    // As another tool might write it: no normals, colours and an extra
    // ushort, doubles and float32 spellings, f_rest out of order, a
    // fixed-size element before the splats and an empty face list after.
    let order: &[(&str, &str)] = &[
        ("double", "rot_3"),
        ("float", "f_rest_8"),
        ("float32", "scale_1"),
        ("uchar", "red"),
        ("float", "x"),
        ("float", "f_rest_7"),
        ("float", "f_rest_6"),
        ("float", "f_rest_5"),
        ("float", "f_rest_4"),
        ("float", "f_rest_3"),
        ("float", "f_rest_2"),
        ("float", "f_rest_1"),
        ("float", "f_rest_0"),
        ("float", "opacity"),
        ("uchar", "green"),
        ("float", "f_dc_2"),
        ("double", "z"),
        ("float", "f_dc_0"),
        ("float", "scale_0"),
        ("float", "rot_0"),
        ("float", "y"),
        ("uchar", "blue"),
        ("float", "rot_2"),
        ("float", "f_dc_1"),
        ("float", "scale_2"),
        ("float", "rot_1"),
        ("ushort", "extra"),
    ];
    let rows: Vec<Vec<f64>> = (0..3)
        .map(|s| order.iter().map(|(_, n)| shuffled_value(n, s)).collect())
        .collect();
    let plain = ply_file(&[
        Element::new(
            "camera",
            &[("double", "fx"), ("uchar", "id")],
            vec![vec![500.0, 1.0], vec![600.0, 2.0]],
        ),
        Element::new("vertex", order, rows),
    ]);
    // An empty face element after the splats, as meshes have.
    let data = header_len(&plain);
    let header = std::str::from_utf8(&plain[..data]).unwrap().replace(
        "end_header\n",
        "element face 0\nproperty list uchar int vertex_indices\nend_header\n",
    );
    let mut bytes = header.into_bytes();
    bytes.extend_from_slice(&plain[data..]);
    let got = decode_ply(&bytes, Path::new("other.ply")).unwrap();
    assert_eq!(got.len(), 3);
    assert_eq!(got.sh_degree, 1);
    let v = |name: &str, s: usize| shuffled_value(name, s) as f32;
    for s in 0..3 {
        assert_eq!(got.means[s], [v("x", s), v("y", s), v("z", s)]);
        assert_eq!(
            got.log_scales[s],
            [v("scale_0", s), v("scale_1", s), v("scale_2", s)]
        );
        assert_eq!(
            got.quats[s],
            [v("rot_0", s), v("rot_1", s), v("rot_2", s), v("rot_3", s)]
        );
        assert_eq!(got.opacity_logits[s], v("opacity", s));
        // Coefficient-major with RGB innermost, from channel-major f_rest:
        // coefficient j of channel c is f_rest_{3c + j - 1}.
        let want = [
            "f_dc_0", "f_dc_1", "f_dc_2", "f_rest_0", "f_rest_3", "f_rest_6", "f_rest_1",
            "f_rest_4", "f_rest_7", "f_rest_2", "f_rest_5", "f_rest_8",
        ]
        .map(|name| v(name, s));
        assert_eq!(&got.sh[s * 12..(s + 1) * 12], &want);
    }
}

#[test]
fn reads_crlf_header() {
    let bytes = encode_ply(&distinct_splats(2, 0));
    let data = header_len(&bytes);
    let header = std::str::from_utf8(&bytes[..data])
        .unwrap()
        .replace('\n', "\r\n");
    let mut crlf = header.into_bytes();
    crlf.extend_from_slice(&bytes[data..]);
    let got = decode_ply(&crlf, Path::new("crlf.ply")).unwrap();
    assert_bit_equal(&got, &distinct_splats(2, 0));
}

#[test]
fn refuses_other_encodings() {
    for encoding in ["ascii", "binary_big_endian"] {
        let text =
            format!("ply\nformat {encoding} 1.0\nelement vertex 0\nproperty float x\nend_header\n");
        let e = decode_error(text.as_bytes());
        assert_eq!(
            e,
            format!(
                "splats.ply:2: PLY format '{encoding}' is not supported: only \
                 binary_little_endian 1.0 is supported (what INRIA 3DGS, gsplat and SuperSplat \
                 write)"
            )
        );
    }
    let e = decode_error(b"ply\nformat binary_little_endian 2.0\nend_header\n");
    assert!(e.contains("PLY version 2.0 is not supported"), "{e}");
}

#[test]
fn names_the_missing_property() {
    let e = decode_error(&inria_zeros(2, 0, "scale_2"));
    assert_eq!(
        e,
        "splats.ply: no property 'scale_2' in element vertex: not a 3DGS splat file"
    );
    // Normals are optional.
    let splats = decode_ply(&inria_zeros(2, 0, "ny"), Path::new("splats.ply")).unwrap();
    assert_eq!(splats.len(), 2);
    // A gap in f_rest names the missing one.
    let mut properties = inria_properties(1, "f_rest_4");
    properties.push(("float", "f_rest_9".into()));
    let rows = vec![vec![0.0; properties.len()]];
    let e = decode_error(&ply_file(&[Element {
        name: "vertex",
        properties,
        rows,
    }]));
    assert!(
        e.contains("no property 'f_rest_4' in element vertex"),
        "{e}"
    );
    // No vertex element at all.
    let e = decode_error(&ply_file(&[Element::new(
        "face",
        &[("float", "x")],
        vec![],
    )]));
    assert_eq!(e, "splats.ply: no element 'vertex': not a 3DGS splat file");
}

#[test]
fn refuses_rest_counts_of_no_degree() {
    let mut properties = inria_properties(0, "");
    for i in 0..5 {
        properties.push(("float", format!("f_rest_{i}")));
    }
    let rows = vec![vec![0.0; properties.len()]];
    let e = decode_error(&ply_file(&[Element {
        name: "vertex",
        properties,
        rows,
    }]));
    assert_eq!(
        e,
        "splats.ply: 5 f_rest_* properties in element vertex: 0, 9, 24 or 45 expected (SH \
         degree 0 to 3)"
    );
}

#[test]
fn refuses_truncated_and_overlong_data() {
    // Degree 0: 17 floats, 68 bytes a row; 2 rows are 136 bytes.
    let bytes = encode_ply(&distinct_splats(2, 0));
    let e = decode_error(&bytes[..bytes.len() - 36]);
    assert_eq!(
        e,
        "splats.ply: has 100 bytes of vertex data, 136 expected (2 rows of 68 bytes)"
    );
    let mut long = bytes.clone();
    long.extend_from_slice(&[0, 0, 0]);
    let e = decode_error(&long);
    assert_eq!(
        e,
        "splats.ply: has 139 bytes of data after the header, 136 expected for the elements it \
         declares"
    );
    // Through a file, the same message.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("splats.ply");
    std::fs::write(&path, &bytes[..bytes.len() - 36]).unwrap();
    let e = read_ply(&path).unwrap_err().to_string();
    assert!(
        e.contains("splats.ply") && e.contains("has 100 bytes of vertex data, 136 expected"),
        "{e}"
    );
    // A missing file is an I/O error naming it.
    let e = read_ply(&dir.path().join("absent.ply"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("absent.ply"), "{e}");
}

#[test]
fn refuses_absurd_counts_before_allocating() {
    let bytes = encode_ply(&distinct_splats(1, 0));
    let text = std::str::from_utf8(&bytes[..header_len(&bytes)]).unwrap();
    // 4e15 rows of 68 bytes: 2.7e17 bytes, which must be checked against
    // the file before any Vec is sized by it.
    let huge = text.replace("element vertex 1", "element vertex 4000000000000000");
    let e = decode_error(huge.as_bytes());
    assert_eq!(
        e,
        "splats.ply: has 0 bytes of vertex data, 272000000000000000 expected \
         (4000000000000000 rows of 68 bytes)"
    );
    // So many that rows times size overflows.
    let max = text.replace(
        "element vertex 1",
        &format!("element vertex {}", usize::MAX),
    );
    let e = decode_error(max.as_bytes());
    assert!(e.contains("more than any file holds"), "{e}");
    // Not a count at all.
    let negative = text.replace("element vertex 1", "element vertex -3");
    let e = decode_error(negative.as_bytes());
    assert_eq!(e, "splats.ply:3: bad row count '-3' of element vertex");
}

#[test]
fn refuses_broken_headers() {
    let e = decode_error(b"\x89PNG\r\n");
    assert_eq!(
        e,
        "splats.ply: not a PLY file (it does not start with a 'ply' line)"
    );
    let bytes = encode_ply(&distinct_splats(1, 0));
    let cut = &bytes[..header_len(&bytes) - 4];
    let e = decode_error(cut);
    assert_eq!(
        e,
        "splats.ply: the PLY header has no 'end_header' line (not a PLY file, or cut short)"
    );
    let e = decode_error(
        b"ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty float16 x\nend_header\n",
    );
    assert_eq!(e, "splats.ply:4: unknown property type 'float16'");
    let e = decode_error(b"ply\nformat binary_little_endian 1.0\nproperty float x\nend_header\n");
    assert_eq!(e, "splats.ply:3: property before any element");
    let e = decode_error(b"ply\nelement vertex 0\nproperty float x\nend_header\n");
    assert_eq!(e, "splats.ply: no 'format' line in the PLY header");
    let e = decode_error(b"ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty float x\nproperty float x\nend_header\n");
    assert_eq!(
        e,
        "splats.ply:5: property 'x' appears twice in element vertex"
    );
    let e = decode_error(b"ply\nformat binary_little_endian 1.0\nvertex 3\nend_header\n");
    assert_eq!(e, "splats.ply:3: unexpected header line 'vertex 3'");
}

#[test]
fn refuses_list_elements_with_rows_before_the_splats() {
    let splats = encode_ply(&distinct_splats(1, 0));
    let data = header_len(&splats);
    let header = std::str::from_utf8(&splats[..data]).unwrap().replace(
        "element vertex 1\n",
        "element face 1\nproperty list uchar int vertex_indices\nelement vertex 1\n",
    );
    let mut bytes = header.into_bytes();
    // One face of three indices, then the splat.
    bytes.push(3);
    for i in 0..3i32 {
        bytes.extend(i.to_le_bytes());
    }
    bytes.extend_from_slice(&splats[data..]);
    let e = decode_error(&bytes);
    assert_eq!(
        e,
        "splats.ply: element face has the list property 'vertex_indices' and 1 rows: the data \
         after it cannot be located (only fixed-size elements may precede the one read)"
    );
}

#[test]
fn write_refuses_inconsistent_splats() {
    let mut splats = distinct_splats(2, 1);
    splats.sh.pop();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.ply");
    let e = write_ply(&path, &splats).unwrap_err().to_string();
    assert!(
        e.contains("bad.ply") && e.contains("cannot write inconsistent splats"),
        "{e}"
    );
    assert!(!path.exists());
}

/// The 18 properties of a newer compressed file's chunk element (the first
/// 12 in older files).
const CHUNK_PROPERTIES: [&str; 18] = [
    "min_x",
    "min_y",
    "min_z",
    "max_x",
    "max_y",
    "max_z",
    "min_scale_x",
    "min_scale_y",
    "min_scale_z",
    "max_scale_x",
    "max_scale_y",
    "max_scale_z",
    "min_r",
    "min_g",
    "min_b",
    "max_r",
    "max_g",
    "max_b",
];

const PACKED: [(&str, &str); 4] = [
    ("uint", "packed_position"),
    ("uint", "packed_rotation"),
    ("uint", "packed_scale"),
    ("uint", "packed_color"),
];

fn chunk_element(values: &[f64]) -> Element {
    let properties: Vec<(&str, &str)> = CHUNK_PROPERTIES[..values.len()]
        .iter()
        .map(|&n| ("float", n))
        .collect();
    Element::new("chunk", &properties, vec![values.to_vec()])
}

/// The SH byte decoding as splat-transform specifies it.
fn sh_byte(n: u8) -> f32 {
    match n {
        0 => -4.0,
        255 => 4.0,
        n => (((f64::from(n) + 0.5) / 256.0 - 0.5) * 8.0) as f32,
    }
}

fn assert_near(got: f32, want: f64, tolerance: f64, what: &str) {
    assert!(
        (f64::from(got) - want).abs() <= tolerance,
        "{what}: {got} vs {want} (tolerance {tolerance})"
    );
}

#[test]
fn decodes_compressed_ply_from_hand_packed_words() {
    let lo = [-1.0, 0.0, 2.0];
    let hi = [3.0, 4.0, 6.0];
    let scale_lo = [-5.0, -4.0, -3.0];
    let scale_hi = [-1.0, 0.0, 1.0];
    let color_lo = [0.1f32, 0.2, 0.3].map(f64::from);
    let color_hi = [0.9f32, 0.8, 0.7].map(f64::from);
    let chunk: Vec<f64> = [lo, hi, scale_lo, scale_hi, color_lo, color_hi].concat();
    // Splat 0 at the minimum, splat 1 at the maximum, splat 2 mid-way.
    // Positions and scales: x << 21 | y << 11 | z, 11-10-11 bits.
    let words_min = 0u32;
    let words_max = 0xffff_ffffu32;
    // 1024 / 2047 and 512 / 1023: packUnorm(0.5) = floor(0.5 * max + 0.5).
    let words_mid = (1024u32 << 21) | (512 << 11) | 1024;
    assert_eq!(words_mid, 0x8010_0400);
    // Rotations: largest index << 30 | three 10-bit components in order.
    // Identity (w largest, index 0): each other component 0 packs to 512.
    let rot_identity = (512u32 << 20) | (512 << 10) | 512;
    assert_eq!(rot_identity, 0x2008_0200);
    // Index 2 (y) largest, the others w = 1023 -> +1/sqrt2, x = 0 ->
    // -1/sqrt2, z = 512: y = sqrt(max(0, 1 - 1 - z^2)) = 0.
    let rot_clamped = (2u32 << 30) | (1023 << 20) | 512;
    assert_eq!(rot_clamped, 0xbff0_0200);
    // (w, x, y, z) = (0.5, 0.7, 0.1, -0.5), unit: x largest (index 1), the
    // others w, y, z packed as floor((v * sqrt2/2 + 0.5) * 1023 + 0.5) =
    // 873, 584, 150.
    let rot_general = (1u32 << 30) | (873 << 20) | (584 << 10) | 150;
    assert_eq!(rot_general, 0x7699_2096);
    // Colours r << 24 | g << 16 | b << 8 | alpha.
    let color = [0x00ff_0080u32, 0xff00_ffff, 0x8080_8000];
    let vertex = Element::new(
        "vertex",
        &PACKED,
        [
            [words_min, rot_identity, words_min, color[0]],
            [words_max, rot_clamped, words_max, color[1]],
            [words_mid, rot_general, words_mid, color[2]],
        ]
        .iter()
        .map(|row| row.iter().map(|&w| f64::from(w)).collect())
        .collect(),
    );
    // SH degree 1: 9 bytes per splat, channel-major as in INRIA files.
    let sh_bytes: [[u8; 9]; 3] = [
        [10, 30, 50, 70, 90, 110, 130, 150, 170],
        [0, 100, 100, 100, 100, 100, 100, 100, 255],
        [128; 9],
    ];
    let rest_names: Vec<String> = (0..9).map(|i| format!("f_rest_{i}")).collect();
    let sh = Element {
        name: "sh",
        properties: rest_names.iter().map(|n| ("uchar", n.clone())).collect(),
        rows: sh_bytes
            .iter()
            .map(|r| r.iter().map(|&b| f64::from(b)).collect())
            .collect(),
    };
    let bytes = ply_file(&[chunk_element(&chunk), vertex, sh]);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scene.compressed.ply");
    std::fs::write(&path, &bytes).unwrap();
    let got = read_ply(&path).unwrap();
    assert_eq!(got.len(), 3);
    assert_eq!(got.sh_degree, 1);
    got.check().unwrap();

    // Ends exactly (lerp(a, b, 0) = a, lerp(a, b, 1) = b).
    assert_eq!(got.means[0], lo.map(|v| v as f32));
    assert_eq!(got.means[1], hi.map(|v| v as f32));
    assert_eq!(got.log_scales[0], scale_lo.map(|v| v as f32));
    assert_eq!(got.log_scales[1], scale_hi.map(|v| v as f32));
    // Mid-way within half a quantisation step (range / 2047 or / 1023).
    let steps = [2047.0, 1023.0, 2047.0];
    for axis in 0..3 {
        let step = (hi[axis] - lo[axis]) / steps[axis];
        let mid = 0.5 * (lo[axis] + hi[axis]);
        assert_near(got.means[2][axis], mid, 0.5 * step + 1e-6, "mid position");
        let step = (scale_hi[axis] - scale_lo[axis]) / steps[axis];
        let mid = 0.5 * (scale_lo[axis] + scale_hi[axis]);
        assert_near(got.log_scales[2][axis], mid, 0.5 * step + 1e-6, "mid scale");
    }

    // Rotations, w-first; one 10-bit step is sqrt2 / 1023 = 0.00138.
    let step = std::f64::consts::SQRT_2 / 1023.0;
    let q = got.quats[0];
    assert_near(q[0], 1.0, 1e-6, "identity w");
    for v in &q[1..] {
        // 512 / 1023 is half a step above the middle.
        assert_near(*v, 0.5 * step, 1e-6, "identity x/y/z");
    }
    let q = got.quats[1];
    assert_near(q[0], f64::from(FRAC_1_SQRT_2), 1e-6, "clamped w");
    assert_near(q[1], -f64::from(FRAC_1_SQRT_2), 1e-6, "clamped x");
    assert_eq!(
        q[2], 0.0,
        "the largest clamps to 0 when the others exceed 1"
    );
    assert_near(q[3], 0.5 * step, 1e-6, "clamped z");
    let q = got.quats[2];
    for (axis, want) in [0.5, 0.7, 0.1, -0.5].into_iter().enumerate() {
        // The largest is derived from the three others: a few steps.
        assert_near(q[axis], want, 2.0 * step, "general rotation");
    }

    // Colours are lerped in the chunk's bounds: dc = (colour - 0.5) / C0.
    let dc = |colour: f64| (colour - 0.5) / SH_C0;
    let rgb = |s: usize| [got.sh[s * 12], got.sh[s * 12 + 1], got.sh[s * 12 + 2]];
    let [r, g, b] = rgb(0);
    assert_near(r, dc(color_lo[0]), 1e-5, "splat 0 red at min");
    assert_near(g, dc(color_hi[1]), 1e-5, "splat 0 green at max");
    assert_near(b, dc(color_lo[2]), 1e-5, "splat 0 blue at min");
    let [r, g, b] = rgb(1);
    assert_near(r, dc(color_hi[0]), 1e-5, "splat 1 red at max");
    assert_near(g, dc(color_lo[1]), 1e-5, "splat 1 green at min");
    assert_near(b, dc(color_hi[2]), 1e-5, "splat 1 blue at max");
    for (c, v) in rgb(2).into_iter().enumerate() {
        let colour = color_lo[c] + (color_hi[c] - color_lo[c]) * 128.0 / 255.0;
        assert_near(v, dc(colour), 1e-5, "splat 2 colour");
    }
    // Alpha is the opacity after the sigmoid: 128/255 -> ln(128/127); 255
    // and 0 clamp to +-40.
    assert_near(
        got.opacity_logits[0],
        (128.0f64 / 127.0).ln(),
        1e-6,
        "logit",
    );
    assert_eq!(got.opacity_logits[1], 40.0);
    assert_eq!(got.opacity_logits[2], -40.0);

    // SH rest: byte f_rest_{3c + j - 1} is coefficient j of channel c.
    for (s, row) in sh_bytes.iter().enumerate() {
        for j in 1..4 {
            for c in 0..3 {
                assert_eq!(
                    got.sh[s * 12 + j * 3 + c],
                    sh_byte(row[3 * c + j - 1]),
                    "splat {s} coefficient {j} channel {c}"
                );
            }
        }
    }
    // Hand-computed: splat 0, green coefficient 2 is f_rest_4 = 90 ->
    // ((90.5 / 256) - 0.5) * 8 = -1.171875; splat 1 red 1 is 0 -> -4, blue 3
    // is 255 -> 4; 128 -> 0.015625.
    assert_eq!(got.sh[2 * 3 + 1], -1.171875);
    assert_eq!(got.sh[12 + 3], -4.0);
    assert_eq!(got.sh[12 + 3 * 3 + 2], 4.0);
    assert_eq!(got.sh[24 + 3], 0.015625);
}

#[test]
fn decodes_older_compressed_ply_without_colour_bounds() {
    let chunk = [
        0.0, 0.0, 0.0, 1.0, 1.0, 1.0, -2.0, -2.0, -2.0, 2.0, 2.0, 2.0,
    ];
    // r = 255, g = 0, b = 51 (0.2), alpha = 51.
    let color = 0xff00_3333u32;
    let vertex = Element::new(
        "vertex",
        &PACKED,
        vec![vec![0.0, f64::from(0x2008_0200u32), 0.0, f64::from(color)]],
    );
    let bytes = ply_file(&[chunk_element(&chunk), vertex]);
    let got = decode_ply(&bytes, Path::new("old.compressed.ply")).unwrap();
    assert_eq!(got.sh_degree, 0);
    assert_eq!(got.sh.len(), 3);
    // Without bounds the colour is the fraction itself.
    assert_near(got.sh[0], 0.5 / SH_C0, 1e-5, "red 1");
    assert_near(got.sh[1], -0.5 / SH_C0, 1e-5, "green 0");
    assert_near(got.sh[2], (0.2 - 0.5) / SH_C0, 1e-5, "blue 0.2");
    assert_near(
        got.opacity_logits[0],
        (0.2f64 / 0.8).ln(),
        1e-6,
        "logit of 0.2",
    );
    assert_eq!(got.means[0], [0.0; 3]);
    assert_eq!(got.log_scales[0], [-2.0; 3]);
}

#[test]
fn refuses_malformed_compressed_ply() {
    let chunk = chunk_element(&[0.0; 12]);
    // packed_color as int, not uint.
    let mut packed = PACKED;
    packed[3] = ("int", "packed_color");
    let vertex = Element::new("vertex", &packed, vec![vec![0.0; 4]]);
    let e = decode_error(&ply_file(&[chunk, vertex]));
    assert_eq!(
        e,
        "splats.ply: property 'packed_color' of element vertex is int, uint expected: not a \
         SuperSplat compressed splat file"
    );
    // 257 splats need 2 chunks.
    let vertex = Element::new("vertex", &PACKED, vec![vec![0.0; 4]; 257]);
    let e = decode_error(&ply_file(&[chunk_element(&[0.0; 12]), vertex]));
    assert_eq!(
        e,
        "splats.ply: 1 chunks for 257 splats, 2 expected (256 splats per chunk)"
    );
    // A missing bound.
    let vertex = Element::new("vertex", &PACKED, vec![vec![0.0; 4]]);
    let e = decode_error(&ply_file(&[chunk_element(&[0.0; 11]), vertex]));
    assert_eq!(
        e,
        "splats.ply: no property 'max_scale_z' in element chunk: not a SuperSplat compressed \
         splat file"
    );
}
