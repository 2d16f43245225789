//! Splats as PLY files.
//!
//! Written in exactly INRIA 3DGS's layout, the one SuperSplat, gsplat, brush
//! and the INRIA viewers read: one `vertex` element of little-endian `float`s
//! `x y z nx ny nz f_dc_0..2 f_rest_0..f_rest_{3(K-1)-1} opacity scale_0..2
//! rot_0..3`, with the normals 0, opacity as its logit, scales as their logs,
//! the rotation w-first, and `f_rest` channel-major (all red coefficients
//! 1..K-1, then green, then blue: INRIA stores `features_rest` as `[N, 3, K-1]`
//! flattened), where [`HostSplats::sh`] is coefficient-major with RGB
//! innermost.
//!
//! Read from that layout as other tools write it too (any property order,
//! extra properties, any PLY scalar type, other elements around `vertex`),
//! and from SuperSplat's / PlayCanvas's compressed PLY (`.compressed.ply`:
//! 256-splat chunks of quantisation bounds, 32-bit packed words per splat and
//! optional 8-bit SH). The compressed decoding follows
//! playcanvas/splat-transform 3.8.0, `src/lib/readers/decompress-ply.ts`
//! (commit 4a99b1497016e46d5d56afcb95d4f39ee9587f5e), cross-checked against
//! its encoder `src/lib/writers/compressed-chunk.ts` and
//! `write-compressed-ply.ts` and against playcanvas/engine
//! `src/scene/gsplat/gsplat-compressed-data.js` (commit
//! 04872a23e7f596af92af7e6c7b89f3c282024ca3); only the opacity clamp is the
//! engine's (`opacity_logit`).

use std::path::Path;

use super::splats::{sh_coeffs, HostSplats, MAX_SH_DEGREE, SH_C0};
use crate::fileio::ply::{parse_header, Element, Field, Header, Scalar};
use crate::fileio::{write_atomically, FileError};

/// Named in errors about files that lack what an INRIA splat file has.
const NOT_SPLATS: &str = "not a 3DGS splat file";

/// Named in errors about files that lack what a compressed splat file has.
const NOT_COMPRESSED: &str = "not a SuperSplat compressed splat file";

/// Splats per chunk of quantisation bounds in the compressed format.
const CHUNK_SPLATS: usize = 256;

/// The bytes of `splats` as an INRIA 3DGS PLY file.
///
/// # Panics
///
/// If `splats.check()` fails (arrays of different lengths); [`write_ply`]
/// reports that as an error instead.
pub fn encode_ply(splats: &HostSplats) -> Vec<u8> {
    if let Err(e) = splats.check() {
        panic!("encode_ply: inconsistent splats: {e}");
    }
    let k = splats.coeffs();
    let mut out = inria_header(splats.len(), splats.sh_degree).into_bytes();
    out.reserve(splats.len() * (14 + 3 * k) * 4);
    let rows = splats
        .means
        .iter()
        .zip(&splats.log_scales)
        .zip(&splats.quats)
        .zip(&splats.opacity_logits)
        .zip(splats.sh.chunks_exact(3 * k));
    for ((((mean, log_scale), quat), &opacity), sh) in rows {
        push_f32s(&mut out, mean);
        push_f32s(&mut out, &[0.0; 3]);
        push_f32s(&mut out, &sh[..3]);
        // Channel-major: every higher coefficient of red, then green, then blue.
        let rest = (0..3).flat_map(|c| sh[3..].chunks_exact(3).map(move |rgb| rgb[c]));
        for v in rest {
            out.extend_from_slice(&v.to_le_bytes());
        }
        push_f32s(&mut out, &[opacity]);
        push_f32s(&mut out, log_scale);
        push_f32s(&mut out, quat);
    }
    out
}

/// Writes `splats` atomically as an INRIA 3DGS PLY file.
pub fn write_ply(path: &Path, splats: &HostSplats) -> Result<(), FileError> {
    splats
        .check()
        .map_err(|e| FileError::invalid(path, format!("cannot write inconsistent splats: {e}")))?;
    write_atomically(path, &encode_ply(splats))
}

/// Reads an INRIA 3DGS PLY or a SuperSplat compressed PLY file.
pub fn read_ply(path: &Path) -> Result<HostSplats, FileError> {
    let bytes = std::fs::read(path).map_err(|e| FileError::io(path, e))?;
    decode_ply(&bytes, path)
}

/// Decodes the bytes of an INRIA 3DGS PLY or a SuperSplat compressed PLY
/// file (told apart by the compressed format's `chunk` element); `path` only
/// labels the errors.
pub fn decode_ply(bytes: &[u8], path: &Path) -> Result<HostSplats, FileError> {
    let (header, body) = parse_header(bytes, path)?;
    let splats = if header.index("chunk").is_some() {
        decode_compressed(&header, body, path)?
    } else {
        decode_inria(&header, body, path)?
    };
    // After the decoders, so that a cut-short element they read is reported
    // by its name rather than by this file-wide count.
    header.check_length(body.len(), path)?;
    Ok(splats)
}

/// The header of an INRIA file of `n` splats at `sh_degree`.
fn inria_header(n: usize, sh_degree: usize) -> String {
    let rest = 3 * (sh_coeffs(sh_degree) - 1);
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
    let mut header = format!("ply\nformat binary_little_endian 1.0\nelement vertex {n}\n");
    for name in names {
        header.push_str("property float ");
        header.push_str(&name);
        header.push('\n');
    }
    header.push_str("end_header\n");
    header
}

/// Appends `values` as little-endian f32 (bit for bit: NaN payloads too).
fn push_f32s(out: &mut Vec<u8>, values: &[f32]) {
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// The SH degree whose higher coefficients make `rest` values (3 per
/// coefficient).
fn degree_from_rest(rest: usize, element: &str, path: &Path) -> Result<usize, FileError> {
    (0..=MAX_SH_DEGREE)
        .find(|&d| 3 * (sh_coeffs(d) - 1) == rest)
        .ok_or_else(|| {
            FileError::invalid(
                path,
                format!(
                    "{rest} f_rest_* properties in element {element}: 0, 9, 24 or 45 expected \
                     (SH degree 0 to 3)"
                ),
            )
        })
}

/// The fields `f_rest_0..f_rest_{count-1}` (all of them: a gap is an error
/// naming the missing one).
fn rest_fields(
    element: &Element,
    count: usize,
    scalar: Option<Scalar>,
    what: &str,
    path: &Path,
) -> Result<Vec<Field>, FileError> {
    (0..count)
        .map(|i| {
            let name = format!("f_rest_{i}");
            match scalar {
                Some(s) => element.typed_field(&name, s, what, path),
                None => element.field(&name, what, path),
            }
        })
        .collect()
}

/// Appends one splat's coefficients in [`HostSplats::sh`]'s order (per
/// coefficient, RGB innermost) from the DC and the channel-major higher
/// coefficients: coefficient `j` (1-based) of channel `c` is
/// `rest(c * (k - 1) + j - 1)`.
fn push_sh(sh: &mut Vec<f32>, dc: [f32; 3], k: usize, rest: impl Fn(usize) -> f32) {
    sh.extend(dc);
    for j in 1..k {
        for c in 0..3 {
            sh.push(rest(c * (k - 1) + j - 1));
        }
    }
}

/// Empty splats with room for `n`.
fn with_capacity(n: usize, sh_degree: usize) -> HostSplats {
    HostSplats {
        means: Vec::with_capacity(n),
        log_scales: Vec::with_capacity(n),
        quats: Vec::with_capacity(n),
        opacity_logits: Vec::with_capacity(n),
        sh_degree,
        sh: Vec::with_capacity(n * sh_coeffs(sh_degree) * 3),
    }
}

/// Decodes the INRIA layout, properties found by name.
fn decode_inria(header: &Header, body: &[u8], path: &Path) -> Result<HostSplats, FileError> {
    let index = header
        .index("vertex")
        .ok_or_else(|| FileError::invalid(path, format!("no element 'vertex': {NOT_SPLATS}")))?;
    let data = header.element_bytes(index, body, path)?;
    let vertex = &header.elements[index];
    let position = vertex.fields(["x", "y", "z"], NOT_SPLATS, path)?;
    let dc = vertex.fields(["f_dc_0", "f_dc_1", "f_dc_2"], NOT_SPLATS, path)?;
    let [opacity] = vertex.fields(["opacity"], NOT_SPLATS, path)?;
    let scale = vertex.fields(["scale_0", "scale_1", "scale_2"], NOT_SPLATS, path)?;
    let rotation = vertex.fields(["rot_0", "rot_1", "rot_2", "rot_3"], NOT_SPLATS, path)?;
    let rest_count = vertex.rest_count();
    let degree = degree_from_rest(rest_count, &vertex.name, path)?;
    let rest = rest_fields(vertex, rest_count, None, NOT_SPLATS, path)?;
    let k = sh_coeffs(degree);
    // `data` holds count rows (checked), so this allocates at most a small
    // multiple of the file's size.
    let mut splats = with_capacity(vertex.count, degree);
    // row_size > 0: the fields above were found in it.
    for row in data.chunks_exact(vertex.row_size) {
        let read = |f: Field| f.f32(row);
        splats.means.push(position.map(read));
        splats.log_scales.push(scale.map(read));
        splats.quats.push(rotation.map(read));
        splats.opacity_logits.push(opacity.f32(row));
        push_sh(&mut splats.sh, dc.map(read), k, |i| rest[i].f32(row));
    }
    Ok(splats)
}

/// One chunk's quantisation bounds (f32 in the file, widened to f64 as the
/// JavaScript decoder computes).
#[derive(Clone, Copy, Debug)]
struct ChunkBounds {
    min: [f64; 3],
    max: [f64; 3],
    scale_min: [f64; 3],
    scale_max: [f64; 3],
    /// (min, max) of the colour, in newer files only.
    color: Option<([f64; 3], [f64; 3])>,
}

/// Reads the compressed format's `chunk` element.
fn read_chunks(header: &Header, body: &[u8], path: &Path) -> Result<Vec<ChunkBounds>, FileError> {
    let index = header
        .index("chunk")
        .ok_or_else(|| FileError::invalid(path, format!("no element 'chunk': {NOT_COMPRESSED}")))?;
    let data = header.element_bytes(index, body, path)?;
    let chunk = &header.elements[index];
    let fields = |names: [&str; 3]| chunk.fields(names, NOT_COMPRESSED, path);
    let min = fields(["min_x", "min_y", "min_z"])?;
    let max = fields(["max_x", "max_y", "max_z"])?;
    let scale_min = fields(["min_scale_x", "min_scale_y", "min_scale_z"])?;
    let scale_max = fields(["max_scale_x", "max_scale_y", "max_scale_z"])?;
    // Older SuperSplat files have no colour bounds: colours then span [0, 1].
    let color = match chunk.field("min_r", NOT_COMPRESSED, path) {
        Ok(_) => Some((
            fields(["min_r", "min_g", "min_b"])?,
            fields(["max_r", "max_g", "max_b"])?,
        )),
        Err(_) => None,
    };
    // row_size > 0: the fields above were found in it.
    Ok(data
        .chunks_exact(chunk.row_size)
        .map(|row| {
            let read = |f: [Field; 3]| f.map(|f| f64::from(f.f32(row)));
            ChunkBounds {
                min: read(min),
                max: read(max),
                scale_min: read(scale_min),
                scale_max: read(scale_max),
                color: color.map(|(lo, hi)| (read(lo), read(hi))),
            }
        })
        .collect())
}

/// Reads the compressed format's optional `sh` element: its degree and, per
/// splat, the channel-major higher coefficients.
fn read_compressed_sh(
    header: &Header,
    body: &[u8],
    n: usize,
    path: &Path,
) -> Result<(usize, Vec<f32>), FileError> {
    let Some(index) = header.index("sh") else {
        return Ok((0, Vec::new()));
    };
    let data = header.element_bytes(index, body, path)?;
    let sh = &header.elements[index];
    if sh.count != n {
        return Err(FileError::invalid(
            path,
            format!("element sh has {} rows for {n} splats", sh.count),
        ));
    }
    let rest_count = sh.rest_count();
    let degree = degree_from_rest(rest_count, &sh.name, path)?;
    if rest_count == 0 {
        return Ok((0, Vec::new()));
    }
    let fields = rest_fields(sh, rest_count, Some(Scalar::U8), NOT_COMPRESSED, path)?;
    let mut rest = Vec::with_capacity(n * rest_count);
    for row in data.chunks_exact(sh.row_size) {
        rest.extend(fields.iter().map(|f| sh_from_byte(f.u8(row))));
    }
    Ok((degree, rest))
}

/// Decodes SuperSplat's compressed layout.
fn decode_compressed(header: &Header, body: &[u8], path: &Path) -> Result<HostSplats, FileError> {
    let chunks = read_chunks(header, body, path)?;
    let index = header.index("vertex").ok_or_else(|| {
        FileError::invalid(path, format!("no element 'vertex': {NOT_COMPRESSED}"))
    })?;
    let data = header.element_bytes(index, body, path)?;
    let vertex = &header.elements[index];
    let packed = |name: &str| vertex.typed_field(name, Scalar::U32, NOT_COMPRESSED, path);
    let position = packed("packed_position")?;
    let rotation = packed("packed_rotation")?;
    let scale = packed("packed_scale")?;
    let color = packed("packed_color")?;
    let n = vertex.count;
    if chunks.len() != n.div_ceil(CHUNK_SPLATS) {
        return Err(FileError::invalid(
            path,
            format!(
                "{} chunks for {n} splats, {} expected ({CHUNK_SPLATS} splats per chunk)",
                chunks.len(),
                n.div_ceil(CHUNK_SPLATS)
            ),
        ));
    }
    let (degree, rest) = read_compressed_sh(header, body, n, path)?;
    let k = sh_coeffs(degree);
    let per_splat = 3 * (k - 1);
    let mut splats = with_capacity(n, degree);
    // row_size >= 16: the four packed words.
    for (i, row) in data.chunks_exact(vertex.row_size).enumerate() {
        // In range: chunks.len() == ceil(n / 256) was checked.
        let bounds = &chunks[i / CHUNK_SPLATS];
        let p = unpack_11_10_11(position.u32(row));
        splats.means.push(to_f32(lerp3(bounds.min, bounds.max, p)));
        splats.quats.push(unpack_rotation(rotation.u32(row)));
        let s = unpack_11_10_11(scale.u32(row));
        splats
            .log_scales
            .push(to_f32(lerp3(bounds.scale_min, bounds.scale_max, s)));
        let (rgb, alpha) = unpack_color(color.u32(row), bounds.color);
        splats.opacity_logits.push(opacity_logit(alpha));
        // The packed colour is what the DC renders to: 0.5 + C0 * dc.
        let dc = rgb.map(|c| ((c - 0.5) / SH_C0) as f32);
        push_sh(&mut splats.sh, dc, k, |j| rest[i * per_splat + j]);
    }
    Ok(splats)
}

/// The low `bits` of `value` as a fraction of their maximum, in [0, 1].
fn unorm(value: u32, bits: u32) -> f64 {
    let max = (1u32 << bits) - 1;
    f64::from(value & max) / f64::from(max)
}

/// `a * (1 - t) + b * t`, the form the JavaScript decoder uses (exact at
/// both ends).
fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a * (1.0 - t) + b * t
}

/// [`lerp`] per axis.
fn lerp3(a: [f64; 3], b: [f64; 3], t: [f64; 3]) -> [f64; 3] {
    [
        lerp(a[0], b[0], t[0]),
        lerp(a[1], b[1], t[1]),
        lerp(a[2], b[2], t[2]),
    ]
}

/// Rounds to f32, as the decoder's Float32Array stores do.
fn to_f32(v: [f64; 3]) -> [f32; 3] {
    v.map(|x| x as f32)
}

/// Position or log-scale fractions: x in bits 21..32 (11 bits), y in bits
/// 11..21 (10), z in bits 0..11 (11).
fn unpack_11_10_11(word: u32) -> [f64; 3] {
    [
        unorm(word >> 21, 11),
        unorm(word >> 11, 10),
        unorm(word, 11),
    ]
}

/// Colour fractions r, g, b (bits 24..32, 16..24, 8..16; stretched to the
/// chunk's colour bounds where there are any) and alpha (bits 0..8, the
/// opacity after the sigmoid).
fn unpack_color(word: u32, bounds: Option<([f64; 3], [f64; 3])>) -> ([f64; 3], f64) {
    let t = [
        unorm(word >> 24, 8),
        unorm(word >> 16, 8),
        unorm(word >> 8, 8),
    ];
    let rgb = match bounds {
        Some((lo, hi)) => lerp3(lo, hi, t),
        None => t,
    };
    (rgb, unorm(word, 8))
}

/// `1 / (sqrt(2) / 2)`, written as the decoder writes it so the f64 is the
/// same: maps a 10-bit fraction minus 0.5 onto [-1/sqrt(2), 1/sqrt(2)], the
/// range of the three smaller components of a unit quaternion.
const ROTATION_NORM: f64 = 1.0 / (std::f64::consts::SQRT_2 * 0.5);

/// "Smallest three" quaternion: bits 30..32 give which of (rot_0, rot_1,
/// rot_2, rot_3) = (w, x, y, z) is the largest (the encoder makes it
/// positive), the three others follow in that order in bits 20..30, 10..20
/// and 0..10, and the largest is `sqrt(1 - sum of their squares)` (0 where
/// quantisation makes that sum exceed 1).
fn unpack_rotation(word: u32) -> [f32; 4] {
    let component = |shift: u32| (unorm(word >> shift, 10) - 0.5) * ROTATION_NORM;
    let (a, b, c) = (component(20), component(10), component(0));
    let m = (1.0 - (a * a + b * b + c * c)).max(0.0).sqrt();
    let q = match word >> 30 {
        0 => [m, a, b, c],
        1 => [a, m, b, c],
        2 => [a, b, m, c],
        _ => [a, b, c, m],
    };
    q.map(|v| v as f32)
}

/// The logit of an 8-bit opacity. splat-transform's decoder gives ±infinity
/// for alpha 0 and 1; this clamps to ±40 as playcanvas/engine's
/// `GSplatCompressedData.decompress` does, so trained or rendered splats
/// never see an infinite logit (sigmoid(±40) is 0 or 1 in f32 anyway).
fn opacity_logit(alpha: f64) -> f32 {
    if alpha <= 0.0 {
        -40.0
    } else if alpha >= 1.0 {
        40.0
    } else {
        (-(1.0 / alpha - 1.0).ln()) as f32
    }
}

/// An 8-bit SH coefficient: 0 and 255 are the ends of [-4, 4], any other
/// byte the middle of its 1/256 bin, `((n + 0.5) / 256 - 0.5) * 8`.
fn sh_from_byte(n: u8) -> f32 {
    let t = match n {
        0 => 0.0,
        255 => 1.0,
        n => (f64::from(n) + 0.5) / 256.0,
    };
    ((t - 0.5) * 8.0) as f32
}
