//! The PLY container: a binary little-endian header of elements with
//! scalar and list properties, parsed and bounds-checked once for every
//! PLY this crate reads (splats in INRIA's and SuperSplat's layouts,
//! coloured point clouds).

use std::path::Path;

use super::FileError;

/// The `end_header` line is looked for in this many bytes at most: a
/// degree-3 INRIA header is about 1.4 KB, so this only bounds the search in
/// files that are not PLY at all.
const MAX_HEADER_BYTES: usize = 1 << 20;

/// A scalar type of a PLY property.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    #[default]
    F32,
    F64,
}

impl Scalar {
    /// The type a header names, under its PLY 1.0 name or its sized alias.
    pub(crate) fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }

    /// Bytes per value.
    pub(crate) fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    /// The PLY 1.0 name, for errors.
    pub(crate) fn name(self) -> &'static str {
        match self {
            Self::I8 => "char",
            Self::U8 => "uchar",
            Self::I16 => "short",
            Self::U16 => "ushort",
            Self::I32 => "int",
            Self::U32 => "uint",
            Self::F32 => "float",
            Self::F64 => "double",
        }
    }

    /// The value at the start of `b` (which holds at least `size()` bytes)
    /// as f32; a float is taken bit for bit, so NaNs stay as written.
    pub(crate) fn read_f32(self, b: &[u8]) -> f32 {
        match self {
            Self::I8 => f32::from(i8::from_le_bytes([b[0]])),
            Self::U8 => f32::from(b[0]),
            Self::I16 => f32::from(i16::from_le_bytes([b[0], b[1]])),
            Self::U16 => f32::from(u16::from_le_bytes([b[0], b[1]])),
            // Past 2^24 these round, as any f32 reader's would.
            Self::I32 => i32::from_le_bytes(le4(b)) as f32,
            Self::U32 => u32::from_le_bytes(le4(b)) as f32,
            Self::F32 => f32::from_le_bytes(le4(b)),
            Self::F64 => f64::from_le_bytes(le8(b)) as f32,
        }
    }
}

/// The first 4 bytes of `b`.
pub(crate) fn le4(b: &[u8]) -> [u8; 4] {
    [b[0], b[1], b[2], b[3]]
}

/// The first 8 bytes of `b`.
pub(crate) fn le8(b: &[u8]) -> [u8; 8] {
    [b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]
}

/// Where one scalar property lies in its element's rows.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Field {
    pub(crate) offset: usize,
    pub(crate) scalar: Scalar,
}

impl Field {
    /// The value in `row` as f32.
    pub(crate) fn f32(self, row: &[u8]) -> f32 {
        self.scalar.read_f32(&row[self.offset..])
    }

    /// The value in `row` of a field checked to be `uint`.
    pub(crate) fn u32(self, row: &[u8]) -> u32 {
        u32::from_le_bytes(le4(&row[self.offset..]))
    }

    /// The value in `row` of a field checked to be `uchar`.
    pub(crate) fn u8(self, row: &[u8]) -> u8 {
        row[self.offset]
    }
}

/// One named scalar property.
#[derive(Debug)]
pub(crate) struct Property {
    pub(crate) name: String,
    pub(crate) field: Field,
}

/// One element of the header: its rows, their scalar properties, and the
/// names of its list properties (which make the row size unknowable).
#[derive(Debug)]
pub(crate) struct Element {
    pub(crate) name: String,
    pub(crate) count: usize,
    pub(crate) properties: Vec<Property>,
    pub(crate) lists: Vec<String>,
    /// Bytes per row of the scalar properties.
    pub(crate) row_size: usize,
}

impl Element {
    /// Adds a scalar property after those already there.
    pub(crate) fn add(&mut self, name: &str, scalar: Scalar) -> Result<(), String> {
        self.check_new(name)?;
        self.properties.push(Property {
            name: name.to_string(),
            field: Field {
                offset: self.row_size,
                scalar,
            },
        });
        self.row_size += scalar.size();
        Ok(())
    }

    /// Refuses a second property of the same name (which one would be meant?).
    pub(crate) fn check_new(&self, name: &str) -> Result<(), String> {
        let taken =
            self.properties.iter().any(|p| p.name == name) || self.lists.iter().any(|l| l == name);
        if taken {
            return Err(format!(
                "property '{name}' appears twice in element {}",
                self.name
            ));
        }
        Ok(())
    }

    /// The property `name`, of any scalar type; `what` says what a file
    /// without it is not.
    pub(crate) fn field(&self, name: &str, what: &str, path: &Path) -> Result<Field, FileError> {
        self.properties
            .iter()
            .find(|p| p.name == name)
            .map(|p| p.field)
            .ok_or_else(|| {
                FileError::invalid(
                    path,
                    format!("no property '{name}' in element {}: {what}", self.name),
                )
            })
    }

    /// The property `name`, which must be of type `scalar`.
    pub(crate) fn typed_field(
        &self,
        name: &str,
        scalar: Scalar,
        what: &str,
        path: &Path,
    ) -> Result<Field, FileError> {
        let field = self.field(name, what, path)?;
        if field.scalar != scalar {
            return Err(FileError::invalid(
                path,
                format!(
                    "property '{name}' of element {} is {}, {} expected: {what}",
                    self.name,
                    field.scalar.name(),
                    scalar.name()
                ),
            ));
        }
        Ok(field)
    }

    /// The properties `names`, of any scalar type.
    pub(crate) fn fields<const N: usize>(
        &self,
        names: [&str; N],
        what: &str,
        path: &Path,
    ) -> Result<[Field; N], FileError> {
        let mut out = [Field::default(); N];
        for (field, name) in out.iter_mut().zip(names) {
            *field = self.field(name, what, path)?;
        }
        Ok(out)
    }

    /// How many properties are named `f_rest_*`.
    pub(crate) fn rest_count(&self) -> usize {
        self.properties
            .iter()
            .filter(|p| p.name.starts_with("f_rest_"))
            .count()
    }

    /// Bytes of the element's data; unknowable (an error) for a list
    /// element with rows, and checked against overflow so an absurd count
    /// cannot wrap into a small size.
    pub(crate) fn byte_len(&self, path: &Path) -> Result<usize, FileError> {
        if self.count == 0 {
            return Ok(0);
        }
        if let Some(list) = self.lists.first() {
            return Err(FileError::invalid(
                path,
                format!(
                    "element {} has the list property '{list}' and {} rows: the data after it \
                     cannot be located (only fixed-size elements may precede the one read)",
                    self.name, self.count
                ),
            ));
        }
        self.count.checked_mul(self.row_size).ok_or_else(|| {
            FileError::invalid(
                path,
                format!(
                    "element {} declares {} rows of {} bytes: more than any file holds",
                    self.name, self.count, self.row_size
                ),
            )
        })
    }
}

/// A parsed PLY header.
#[derive(Debug)]
pub(crate) struct Header {
    pub(crate) elements: Vec<Element>,
}

impl Header {
    /// The position of the element `name`.
    pub(crate) fn index(&self, name: &str) -> Option<usize> {
        self.elements.iter().position(|e| e.name == name)
    }

    /// The data of element `index` in `body` (the bytes after the header).
    /// The size is checked before anything is allocated for the rows, so a
    /// header claiming billions of rows fails here instead of in `Vec`.
    pub(crate) fn element_bytes<'a>(
        &self,
        index: usize,
        body: &'a [u8],
        path: &Path,
    ) -> Result<&'a [u8], FileError> {
        let mut start = 0usize;
        for e in &self.elements[..index] {
            start = start.checked_add(e.byte_len(path)?).ok_or_else(|| {
                FileError::invalid(path, "the header declares more data than any file holds")
            })?;
        }
        let element = &self.elements[index];
        let len = element.byte_len(path)?;
        let available = body.len().saturating_sub(start);
        if available < len || start > body.len() {
            return Err(FileError::invalid(
                path,
                format!(
                    "has {available} bytes of {} data, {len} expected ({} rows of {} bytes)",
                    element.name, element.count, element.row_size
                ),
            ));
        }
        Ok(&body[start..start + len])
    }

    /// Checks that `body_len` bytes are exactly what the elements declare,
    /// where that is knowable (no list element with rows): a mismatch means
    /// the header does not describe the data, and the values read would be
    /// garbage.
    pub(crate) fn check_length(&self, body_len: usize, path: &Path) -> Result<(), FileError> {
        if self
            .elements
            .iter()
            .any(|e| e.count > 0 && !e.lists.is_empty())
        {
            return Ok(());
        }
        let mut total = 0usize;
        for e in &self.elements {
            total = total.checked_add(e.byte_len(path)?).ok_or_else(|| {
                FileError::invalid(path, "the header declares more data than any file holds")
            })?;
        }
        if total != body_len {
            return Err(FileError::invalid(
                path,
                format!(
                    "has {body_len} bytes of data after the header, {total} expected for the \
                     elements it declares"
                ),
            ));
        }
        Ok(())
    }
}

/// Parses the header shared by both layouts; returns it and the bytes after
/// it.
pub(crate) fn parse_header<'a>(
    bytes: &'a [u8],
    path: &Path,
) -> Result<(Header, &'a [u8]), FileError> {
    if !(bytes.starts_with(b"ply\n") || bytes.starts_with(b"ply\r\n")) {
        return Err(FileError::invalid(
            path,
            "not a PLY file (it does not start with a 'ply' line)",
        ));
    }
    let (text, body_start) = header_text(bytes, path)?;
    let mut elements: Vec<Element> = Vec::new();
    let mut has_format = false;
    // Line 1 is the 'ply' checked above.
    for (i, line) in text.lines().enumerate().skip(1) {
        let line_no = i + 1;
        let at_line = |msg: String| FileError::parse(path, line_no, msg);
        let words: Vec<&str> = line.split_ascii_whitespace().collect();
        match words.as_slice() {
            [] | ["comment", ..] | ["obj_info", ..] => {}
            ["format", encoding, version] => {
                check_format(encoding, version).map_err(at_line)?;
                has_format = true;
            }
            ["element", name, count] => {
                if elements.iter().any(|e| e.name == *name) {
                    return Err(at_line(format!("element '{name}' appears twice")));
                }
                let count = count
                    .parse::<usize>()
                    .map_err(|_| at_line(format!("bad row count '{count}' of element {name}")))?;
                elements.push(Element {
                    name: name.to_string(),
                    count,
                    properties: Vec::new(),
                    lists: Vec::new(),
                    row_size: 0,
                });
            }
            ["property", "list", count_type, item_type, name] => {
                let element = elements
                    .last_mut()
                    .ok_or_else(|| at_line("property before any element".into()))?;
                for t in [count_type, item_type] {
                    Scalar::parse(t)
                        .ok_or_else(|| at_line(format!("unknown property type '{t}'")))?;
                }
                element.check_new(name).map_err(at_line)?;
                element.lists.push(name.to_string());
            }
            ["property", scalar, name] => {
                let element = elements
                    .last_mut()
                    .ok_or_else(|| at_line("property before any element".into()))?;
                let scalar = Scalar::parse(scalar)
                    .ok_or_else(|| at_line(format!("unknown property type '{scalar}'")))?;
                element.add(name, scalar).map_err(at_line)?;
            }
            _ => return Err(at_line(format!("unexpected header line '{line}'"))),
        }
    }
    if !has_format {
        return Err(FileError::invalid(
            path,
            "no 'format' line in the PLY header",
        ));
    }
    Ok((Header { elements }, &bytes[body_start..]))
}

/// The header's text before the `end_header` line, and where the data
/// starts (after that line's newline; `\r\n` line ends are accepted).
pub(crate) fn header_text(bytes: &[u8], path: &Path) -> Result<(String, usize), FileError> {
    let window = &bytes[..bytes.len().min(MAX_HEADER_BYTES)];
    let mut start = 0;
    for line in window.split_inclusive(|&b| b == b'\n') {
        let end = start + line.len();
        if line.ends_with(b"\n") && line.trim_ascii() == b"end_header" {
            // Comments may hold any bytes; the keywords are ASCII either way.
            return Ok((String::from_utf8_lossy(&bytes[..start]).into_owned(), end));
        }
        start = end;
    }
    Err(FileError::invalid(
        path,
        "the PLY header has no 'end_header' line (not a PLY file, or cut short)",
    ))
}

/// Accepts only the encoding every splat tool writes.
pub(crate) fn check_format(encoding: &str, version: &str) -> Result<(), String> {
    const SUPPORTED: &str = "only binary_little_endian 1.0 is supported (what INRIA 3DGS, \
                             gsplat and SuperSplat write)";
    match (encoding, version) {
        ("binary_little_endian", "1.0") => Ok(()),
        ("binary_little_endian", v) => {
            Err(format!("PLY version {v} is not supported: {SUPPORTED}"))
        }
        (e, _) => Err(format!("PLY format '{e}' is not supported: {SUPPORTED}")),
    }
}
