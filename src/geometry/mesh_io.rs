//! Scanners' mesh formats: PLY (ascii, binary little and big endian, through `ply-rs-bw`) and
//! STL (ascii and binary, through `stl_io`), read into the vertex and index buffers that
//! [`Mesh::from_triangles`](crate::geometry::mesh::Mesh::from_triangles) cleans.
//!
//! The readers work on the whole file in memory and check every count a header declares against
//! the bytes that follow it before they allocate, so a malformed or hostile file costs at most a
//! pass over its own bytes. Every error says what is wrong and where: the element and its index,
//! and the line (ascii) or byte offset (binary) at which it starts.

use std::collections::HashMap;
use std::fmt;
use std::io::{Cursor, ErrorKind};
use std::path::Path;

use nalgebra::Point3;
use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{ElementDef, Encoding, Header, Property, PropertyAccess, PropertyAccessResult, PropertyType, ScalarType};

/// Vertex positions (mm) and triangles as read from a file, before cleaning.
pub type Buffers = (Vec<Point3<f64>>, Vec<[u32; 3]>);

/// The mesh file formats [`Mesh::load`](crate::geometry::mesh::Mesh::load) reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeshFormat {
    /// Wavefront OBJ (text).
    Obj,
    /// Stanford PLY (ascii or binary).
    Ply,
    /// STL (ascii or binary).
    Stl,
}

impl MeshFormat {
    /// The format a path's extension names (`.obj`, `.ply`, `.stl`, any case), if any.
    pub fn from_path(path: &Path) -> Option<MeshFormat> {
        match path.extension()?.to_str()?.to_ascii_lowercase().as_str() {
            "obj" => Some(MeshFormat::Obj),
            "ply" => Some(MeshFormat::Ply),
            "stl" => Some(MeshFormat::Stl),
            _ => None,
        }
    }
}

/// Where in a file an element starts: a 1-based line (ascii) or a 0-based byte offset (binary).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Place {
    /// 1-based line number in a text file.
    Line(usize),
    /// 0-based byte offset in a binary file.
    Byte(usize),
}

impl fmt::Display for Place {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Place::Line(n) => write!(f, "line {n}"),
            Place::Byte(n) => write!(f, "byte {n}"),
        }
    }
}

/// What can be wrong with a PLY or STL file (the file itself is named by the caller).
#[derive(Debug, thiserror::Error)]
pub enum FormatError {
    /// The extension names no mesh format.
    #[error("unknown mesh file type `.{ext}` (expected .obj, .ply or .stl)")]
    UnknownExtension {
        /// The extension found (empty if none).
        ext: String,
    },
    /// The file has no bytes at all.
    #[error("the file is empty")]
    EmptyFile,
    /// The file does not start with the PLY magic word.
    #[error("not a PLY file: it does not start with the line `ply`")]
    NotPly,
    /// ply-rs-bw rejected the header.
    #[error("cannot read the PLY header: {reason}")]
    PlyHeader {
        /// The parser's message, on one line.
        reason: String,
    },
    /// The header declares no element of the needed name.
    #[error("the PLY header declares no `{element}` element (it declares: {declared})")]
    MissingElement {
        /// The element looked for (`vertex`, `face`).
        element: &'static str,
        /// The elements the header declares.
        declared: String,
    },
    /// An element lacks a property the mesh needs.
    #[error("the PLY element `{element}` has no `{property}` property (it has: {declared})")]
    MissingProperty {
        /// The element (`vertex`, `face`).
        element: &'static str,
        /// The property looked for.
        property: &'static str,
        /// The properties the element declares.
        declared: String,
    },
    /// A property has a type the mesh cannot use.
    #[error("the PLY property `{element}.{property}` is a {found}; expected {expected}")]
    PropertyType {
        /// The element.
        element: &'static str,
        /// The property.
        property: String,
        /// The declared type.
        found: String,
        /// What would have been accepted.
        expected: &'static str,
    },
    /// An element of empty entries declares more of them than the file has bytes left.
    #[error("the PLY header declares {count} `{element}` entries of {min_bytes} bytes each, more than the {available} bytes that follow")]
    CountTooLarge {
        /// The element.
        element: String,
        /// The declared count.
        count: usize,
        /// The fewest bytes one entry takes.
        min_bytes: usize,
        /// Bytes left in the file where the element starts.
        available: usize,
    },
    /// The file ends before every declared entry was read.
    #[error("truncated: the file ends inside `{element}` {index} of {count} ({place})")]
    Truncated {
        /// The element.
        element: String,
        /// 0-based index of the entry that could not be read.
        index: usize,
        /// The declared count.
        count: usize,
        /// Where that entry starts.
        place: Place,
    },
    /// Data after the last entry the header declares: a header whose counts are short.
    #[error(
        "{place}: data after the last element the header declares ({bytes} more bytes): the header's counts are short of the file's, or the file holds something else"
    )]
    TrailingData {
        /// Where the data after the declared entries starts.
        place: Place,
        /// How many bytes follow (whitespace after an ascii file's last line is not counted).
        bytes: usize,
    },
    /// One entry could not be parsed.
    #[error("`{element}` {index} ({place}): {reason}")]
    BadEntry {
        /// The element.
        element: String,
        /// 0-based index of the entry.
        index: usize,
        /// Where it starts.
        place: Place,
        /// The parser's message, on one line.
        reason: String,
    },
    /// A face names a vertex that does not exist.
    #[error("face {face} ({place}) references vertex {vertex} but the file has {n_vertices} vertices (indices start at 0)")]
    FaceIndex {
        /// 0-based index of the face in the file.
        face: usize,
        /// Where it starts.
        place: Place,
        /// The bad index.
        vertex: i64,
        /// Number of vertices the file declares.
        n_vertices: usize,
    },
    /// A face with fewer than three corners.
    #[error("face {face} ({place}) has {n_corners} corners; a face needs at least 3")]
    ShortFace {
        /// 0-based index of the face in the file.
        face: usize,
        /// Where it starts.
        place: Place,
        /// How many corners it lists.
        n_corners: usize,
    },
    /// A vertex with a NaN or infinite coordinate.
    #[error("{what} ({place}) has a non-finite coordinate ({x}, {y}, {z})")]
    NonFinite {
        /// The element (`vertex 3`, `facet 12`).
        what: String,
        /// Where it starts.
        place: Place,
        /// Its x coordinate.
        x: f64,
        /// Its y coordinate.
        y: f64,
        /// Its z coordinate.
        z: f64,
    },
    /// The file is well formed but has no faces.
    #[error("the file has no faces ({detail})")]
    NoFaces {
        /// Why ("the `face` element has 0 entries", ...).
        detail: String,
    },
    /// A binary STL whose triangle count disagrees with its size.
    #[error(
        "binary STL: the header says {n_triangles} triangles, which take 84 + 50 × {n_triangles} = {expected} bytes, but the file has {actual} bytes (and it is not an ascii STL: it does not start with `solid` or holds NUL bytes)"
    )]
    StlSize {
        /// The count in bytes 80..84.
        n_triangles: u32,
        /// The size that count implies.
        expected: u64,
        /// The file's size.
        actual: usize,
    },
    /// Too short to be a binary STL and not an ascii one.
    #[error(
        "not an STL file: {actual} bytes is shorter than a binary STL header (84 bytes) and it does not start with `solid` (ascii STL)"
    )]
    StlTooShort {
        /// The file's size.
        actual: usize,
    },
    /// More STL corners than `u32` indices can address.
    #[error("the STL has more than {n_facets} facets; their corners do not fit u32 indices")]
    TooLarge {
        /// Facets read so far.
        n_facets: usize,
    },
    /// stl_io rejected an ascii STL facet.
    #[error("ascii STL, facet {facet}: {reason}")]
    StlAscii {
        /// 0-based index of the facet.
        facet: usize,
        /// The parser's message.
        reason: String,
    },
}

/// The PLY reader's message for an ASCII entry that does not parse (`Parse error. Value: '7.39'
/// Error: ParseIntError { kind: InvalidDigit }`), in words: which value is not what its
/// property is, and the likeliest cause.
fn ascii_entry_error(message: &str, element: &str) -> String {
    let value = message.split("Value: '").nth(1).and_then(|v| v.split('\'').next());
    let kind = if message.contains("ParseIntError") {
        Some("an integer")
    } else if message.contains("ParseFloatError") {
        Some("a number")
    } else {
        None
    };
    match (value, kind) {
        (Some(v), Some(k)) => format!(
            "`{v}` is not {k}, as the header's `{element}` properties ask (does the header count an element short, so that other lines are read as `{element}`s?)"
        ),
        _ => message.to_string(),
    }
}

/// One line of a parser message: newlines and tabs become single spaces.
fn one_line(message: &str) -> String {
    message.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// The value of a numeric PLY scalar as `f64` (exact for every PLY scalar type).
fn scalar_f64(p: &Property) -> Option<f64> {
    Some(match *p {
        Property::Char(v) => v.into(),
        Property::UChar(v) => v.into(),
        Property::Short(v) => v.into(),
        Property::UShort(v) => v.into(),
        Property::Int(v) => v.into(),
        Property::UInt(v) => v.into(),
        Property::Float(v) => v.into(),
        Property::Double(v) => v,
        _ => return None,
    })
}

/// The entries of an integer PLY list as `i64` (exact for every integer type).
fn int_list(p: Property) -> Option<Vec<i64>> {
    Some(match p {
        Property::ListChar(v) => v.into_iter().map(i64::from).collect(),
        Property::ListUChar(v) => v.into_iter().map(i64::from).collect(),
        Property::ListShort(v) => v.into_iter().map(i64::from).collect(),
        Property::ListUShort(v) => v.into_iter().map(i64::from).collect(),
        Property::ListInt(v) => v.into_iter().map(i64::from).collect(),
        Property::ListUInt(v) => v.into_iter().map(i64::from).collect(),
        _ => return None,
    })
}

/// A PLY `vertex` entry: its x, y, z, whatever their numeric type; other properties ignored.
#[derive(Default)]
struct PlyVertex([f64; 3]);

impl PropertyAccess for PlyVertex {
    fn new() -> Self {
        PlyVertex::default()
    }

    fn set_property(&mut self, name: &str, property: Property) -> PropertyAccessResult {
        let axis = match name {
            "x" => 0,
            "y" => 1,
            "z" => 2,
            _ => return PropertyAccessResult::Ignored,
        };
        match scalar_f64(&property) {
            Some(v) => {
                self.0[axis] = v;
                PropertyAccessResult::Set
            }
            None => PropertyAccessResult::UnsupportedType,
        }
    }
}

/// A PLY `face` entry: its corner list (`vertex_indices` or `vertex_index`); others ignored.
#[derive(Default)]
struct PlyFace(Vec<i64>);

impl PropertyAccess for PlyFace {
    fn new() -> Self {
        PlyFace::default()
    }

    fn set_property(&mut self, name: &str, property: Property) -> PropertyAccessResult {
        if !FACE_LISTS.contains(&name) {
            return PropertyAccessResult::Ignored;
        }
        match int_list(property) {
            Some(v) => {
                self.0 = v;
                PropertyAccessResult::Set
            }
            None => PropertyAccessResult::UnsupportedType,
        }
    }
}

/// An entry of any other element, read only to get past it.
struct PlySkip;

impl PropertyAccess for PlySkip {
    fn new() -> Self {
        PlySkip
    }
}

/// The names under which PLY writers store a face's corner list.
const FACE_LISTS: [&str; 2] = ["vertex_indices", "vertex_index"];

/// Bytes of one PLY scalar in a binary file.
fn scalar_bytes(t: &ScalarType) -> usize {
    match t {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    }
}

/// Whether a PLY scalar type holds integers (face corner lists must).
fn is_integer(t: &ScalarType) -> bool {
    !matches!(t, ScalarType::Float | ScalarType::Double)
}

/// Checks the header has what a mesh needs; returns the declared vertex count.
fn check_ply_header(header: &Header) -> Result<usize, FormatError> {
    let declared = |names: Vec<&String>| {
        if names.is_empty() { "nothing".to_string() } else { names.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(", ") }
    };
    let element = |name: &'static str| {
        header
            .elements
            .get(name)
            .ok_or_else(|| FormatError::MissingElement { element: name, declared: declared(header.elements.keys().collect()) })
    };
    let vertex = element("vertex")?;
    for axis in ["x", "y", "z"] {
        let Some(p) = vertex.properties.get(axis) else {
            return Err(FormatError::MissingProperty {
                element: "vertex",
                property: axis,
                declared: declared(vertex.properties.keys().collect()),
            });
        };
        if let PropertyType::List(..) = p.data_type {
            return Err(FormatError::PropertyType {
                element: "vertex",
                property: axis.into(),
                found: format!("{:?}", p.data_type),
                expected: "a number",
            });
        }
    }
    let face = element("face").map_err(|_| FormatError::NoFaces {
        detail: format!(
            "the PLY header declares no `face` element, only {}: a point cloud is not a model",
            declared(header.elements.keys().collect())
        ),
    })?;
    let lists: Vec<&str> = FACE_LISTS.into_iter().filter(|n| face.properties.contains_key(*n)).collect();
    match lists.as_slice() {
        [] => {
            return Err(FormatError::MissingProperty {
                element: "face",
                property: "vertex_indices",
                declared: declared(face.properties.keys().collect()),
            });
        }
        [name] => match &face.properties[*name].data_type {
            PropertyType::List(_, t) if is_integer(t) => {}
            other => {
                return Err(FormatError::PropertyType {
                    element: "face",
                    property: (*name).into(),
                    found: format!("{other:?}"),
                    expected: "a list of integers",
                });
            }
        },
        _ => {
            return Err(FormatError::PropertyType {
                element: "face",
                property: "vertex_indices".into(),
                found: "second corner list beside `vertex_index`".into(),
                expected: "exactly one of `vertex_indices` and `vertex_index`",
            });
        }
    }
    if face.count == 0 {
        return Err(FormatError::NoFaces { detail: "the PLY `face` element has 0 entries".into() });
    }
    Ok(vertex.count)
}

/// The payload after the header, read entry by entry so that every error knows its place.
struct Payload<'a> {
    bytes: &'a [u8],
    pos: usize,
    /// 1-based number of the last line consumed (ascii).
    line: usize,
    encoding: Encoding,
}

impl Payload<'_> {
    /// How many entries of `def` the bytes left can hold at most: the capacity to reserve.
    ///
    /// Each entry takes at least a line (ascii) or its scalars and list counts (binary), so
    /// reading stops at the file's end whatever the header claims; only a binary element without
    /// properties takes no bytes, and its count is refused when it exceeds the bytes left.
    fn capacity(&self, def: &ElementDef) -> Result<usize, FormatError> {
        let min_bytes = match self.encoding {
            Encoding::Ascii => 1,
            _ => def
                .properties
                .values()
                .map(|p| match &p.data_type {
                    PropertyType::Scalar(t) => scalar_bytes(t),
                    PropertyType::List(count, _) => scalar_bytes(count),
                })
                .sum::<usize>(),
        };
        let available = self.bytes.len() - self.pos;
        if min_bytes == 0 && def.count > available {
            return Err(FormatError::CountTooLarge { element: def.name.clone(), count: def.count, min_bytes, available });
        }
        Ok(def.count.min(available / min_bytes.max(1)))
    }

    /// After the last element: nothing but whitespace may follow an ascii file's entries, and
    /// nothing but a line end or two a binary file's, or the header's counts are short of what the file holds
    /// (whose entries would otherwise be dropped without a word).
    fn finish(&self) -> Result<(), FormatError> {
        let rest = &self.bytes[self.pos.min(self.bytes.len())..];
        match self.encoding {
            Encoding::Ascii => match rest.iter().position(|b| !b.is_ascii_whitespace()) {
                None => Ok(()),
                Some(at) => {
                    let line = self.line + 1 + rest[..at].iter().filter(|&&b| b == b'\n').count();
                    let bytes = rest.trim_ascii().len();
                    Err(FormatError::TrailingData { place: Place::Line(line), bytes })
                }
            },
            // A line end or two some writers leave after the binary data.
            _ if rest.len() <= 16 && rest.iter().all(u8::is_ascii_whitespace) => Ok(()),
            _ => Err(FormatError::TrailingData { place: Place::Byte(self.pos), bytes: rest.len() }),
        }
    }

    /// Reads every entry of `def`, handing each with its index and place to `each`.
    fn read<E: PropertyAccess>(
        &mut self,
        def: &ElementDef,
        mut each: impl FnMut(usize, Place, E) -> Result<(), FormatError>,
    ) -> Result<(), FormatError> {
        self.capacity(def)?;
        let parser = Parser::<E>::new();
        for index in 0..def.count {
            let truncated = |place| FormatError::Truncated { element: def.name.clone(), index, count: def.count, place };
            let bad = |place, reason: &str| FormatError::BadEntry { element: def.name.clone(), index, place, reason: one_line(reason) };
            let (place, entry) = match self.encoding {
                Encoding::Ascii => {
                    // Skip blank lines, which some writers leave between elements.
                    let text = loop {
                        if self.pos >= self.bytes.len() {
                            return Err(truncated(Place::Line(self.line + 1)));
                        }
                        let rest = &self.bytes[self.pos..];
                        let end = rest.iter().position(|&b| b == b'\n').unwrap_or(rest.len());
                        self.pos += (end + 1).min(rest.len());
                        self.line += 1;
                        let text = rest[..end].strip_suffix(b"\r").unwrap_or(&rest[..end]);
                        if !text.iter().all(u8::is_ascii_whitespace) {
                            break text;
                        }
                    };
                    let place = Place::Line(self.line);
                    let text = std::str::from_utf8(text).map_err(|_| bad(place, "the line is not text"))?;
                    (place, parser.read_ascii_element(text, def).map_err(|e| bad(place, &ascii_entry_error(&e.to_string(), &def.name)))?)
                }
                encoding => {
                    let place = Place::Byte(self.pos);
                    let mut rest = &self.bytes[self.pos..];
                    let before = rest.len();
                    let entry = match encoding {
                        Encoding::BinaryBigEndian => parser.read_big_endian_element(&mut rest, def),
                        _ => parser.read_little_endian_element(&mut rest, def),
                    }
                    .map_err(|e| if e.kind() == ErrorKind::UnexpectedEof { truncated(place) } else { bad(place, &e.to_string()) })?;
                    self.pos += before - rest.len();
                    (place, entry)
                }
            };
            each(index, place, entry)?;
        }
        Ok(())
    }
}

/// Reads a PLY file (ascii, binary little or big endian): `vertex` x/y/z of any numeric type,
/// `face` corner lists (`vertex_indices` or `vertex_index`) triangulated as fans from their first
/// corner; every other element and property is skipped.
pub fn read_ply(bytes: &[u8]) -> Result<Buffers, FormatError> {
    if bytes.is_empty() {
        return Err(FormatError::EmptyFile);
    }
    let magic = bytes.split(|&b| b == b'\n').next().unwrap_or_default();
    if magic.trim_ascii() != b"ply" {
        return Err(FormatError::NotPly);
    }
    let mut reader = Reader::new(bytes);
    let header =
        Parser::<PlySkip>::new().read_header(&mut reader).map_err(|e| FormatError::PlyHeader { reason: one_line(&e.to_string()) })?;
    let header_len = bytes.len() - reader.get_ref().len();
    let n_vertices = check_ply_header(&header)?;
    let mut payload =
        Payload { bytes, pos: header_len, line: bytes[..header_len].iter().filter(|&&b| b == b'\n').count(), encoding: header.encoding };
    let mut vertices: Vec<Point3<f64>> = Vec::new();
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    for def in header.elements.values() {
        match def.name.as_str() {
            "vertex" => {
                vertices.reserve(payload.capacity(def)?);
                payload.read(def, |index, place, PlyVertex([x, y, z])| {
                    if !(x.is_finite() && y.is_finite() && z.is_finite()) {
                        return Err(FormatError::NonFinite { what: format!("vertex {index}"), place, x, y, z });
                    }
                    vertices.push(Point3::new(x, y, z));
                    Ok(())
                })?;
            }
            "face" => {
                triangles.reserve(payload.capacity(def)?);
                payload.read(def, |face, place, PlyFace(corners)| {
                    if corners.len() < 3 {
                        return Err(FormatError::ShortFace { face, place, n_corners: corners.len() });
                    }
                    if let Some(&vertex) = corners.iter().find(|&&v| v < 0 || v as usize >= n_vertices) {
                        return Err(FormatError::FaceIndex { face, place, vertex, n_vertices });
                    }
                    // Below n_vertices, which from_triangles refuses unless it fits u32.
                    let c: Vec<u32> = corners.iter().map(|&v| v as u32).collect();
                    triangles.extend((1..c.len() - 1).map(|k| [c[0], c[k], c[k + 1]]));
                    Ok(())
                })?;
            }
            _ => payload.read(def, |_, _, PlySkip| Ok(()))?,
        }
    }
    payload.finish()?;
    Ok((vertices, triangles))
}

/// Reads an STL file. Binary when the size is `84 + 50 n` for the count `n` in bytes 80..84
/// (some binary writers start the header with `solid` too), else ascii when it starts with
/// `solid` and holds no NUL byte; anything else is refused before any allocation. Every facet
/// lists its own three corners; bit-equal corners are merged here.
pub fn read_stl(bytes: &[u8]) -> Result<Buffers, FormatError> {
    if bytes.is_empty() {
        return Err(FormatError::EmptyFile);
    }
    let count = bytes.get(80..84).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]));
    let binary_size = count.map(|n| 84 + 50 * u64::from(n));
    let looks_ascii = bytes.trim_ascii_start().starts_with(b"solid") && !bytes.contains(&0);
    if binary_size == Some(bytes.len() as u64) {
        read_stl_binary(bytes)
    } else if looks_ascii {
        read_stl_ascii(bytes)
    } else {
        match (count, binary_size) {
            (Some(n_triangles), Some(expected)) => Err(FormatError::StlSize { n_triangles, expected, actual: bytes.len() }),
            _ => Err(FormatError::StlTooShort { actual: bytes.len() }),
        }
    }
}

/// A binary STL whose size already matches its count.
fn read_stl_binary(bytes: &[u8]) -> Result<Buffers, FormatError> {
    // stl_io takes any file whose first line starts with "solid " for ascii; the 80-byte header
    // of a binary file means nothing, so blank out such a start.
    let patched: Vec<u8>;
    let data = if bytes.starts_with(b"solid") {
        patched = [&[b' '; 5][..], &bytes[5..]].concat();
        &patched[..]
    } else {
        bytes
    };
    let n = (bytes.len() - 84) / 50;
    if n == 0 {
        return Err(FormatError::NoFaces { detail: "the binary STL header says 0 triangles".into() });
    }
    // n is bounded by the file size, checked by the caller.
    let mut facets = Facets { triangles: Vec::with_capacity(n), ..Facets::default() };
    let mut cursor = Cursor::new(data);
    let reader = stl_io::create_stl_reader(&mut cursor).map_err(|_| FormatError::StlTooShort { actual: bytes.len() })?;
    for (facet, t) in reader.enumerate() {
        let place = Place::Byte(84 + 50 * facet);
        let t = t.map_err(|_| FormatError::Truncated { element: "facet".into(), index: facet, count: n, place })?;
        if let Some([x, y, z]) = t.vertices.iter().map(|v| v.0.map(f64::from)).find(|c| c.iter().any(|c| !c.is_finite())) {
            return Err(FormatError::NonFinite { what: format!("facet {facet}"), place, x, y, z });
        }
        facets.push(&t)?;
    }
    Ok(facets.into_buffers())
}

/// An ascii STL (`solid`, then `facet normal` / `outer loop` / 3 × `vertex` / `endloop` /
/// `endfacet` blocks, then `endsolid`).
fn read_stl_ascii(bytes: &[u8]) -> Result<Buffers, FormatError> {
    // stl_io wants the first line to read "solid <name>"; a bare "solid" is common too.
    let text = bytes.trim_ascii_start();
    let first_end = text.iter().position(|&b| b == b'\n').unwrap_or(text.len());
    let normalized = [&b"solid model\n"[..], text.get(first_end + 1..).unwrap_or_default()].concat();
    let mut cursor = Cursor::new(&normalized[..]);
    let reader = stl_io::create_stl_reader(&mut cursor).map_err(|e| FormatError::StlAscii { facet: 0, reason: e.to_string() })?;
    let mut facets = Facets::default();
    for (facet, t) in reader.enumerate() {
        let t = t.map_err(|e| FormatError::StlAscii { facet, reason: one_line(&e.to_string()) })?;
        // stl_io itself refuses non-finite ascii numbers ("expected finite f32").
        facets.push(&t)?;
    }
    if facets.triangles.is_empty() {
        return Err(FormatError::NoFaces { detail: "the ascii STL has no facets".into() });
    }
    Ok(facets.into_buffers())
}

/// Facets being collected, their corners merged as they come: STL repeats every shared corner,
/// and merging here (bit-equal positions, `-0.0` equal to `0.0`) keeps the cleaning step from
/// warning about what is simply how the format stores a mesh.
#[derive(Default)]
struct Facets {
    vertices: Vec<Point3<f64>>,
    triangles: Vec<[u32; 3]>,
    index_of: HashMap<[u32; 3], u32>,
}

impl Facets {
    /// Appends a facet, reusing corners already seen.
    fn push(&mut self, t: &stl_io::Triangle) -> Result<(), FormatError> {
        let mut tri = [0u32; 3];
        for (slot, v) in tri.iter_mut().zip(&t.vertices) {
            let key = v.0.map(|c| (c + 0.0).to_bits());
            let next = u32::try_from(self.vertices.len())
                .ok()
                .filter(|&n| n < u32::MAX)
                .ok_or(FormatError::TooLarge { n_facets: self.triangles.len() })?;
            *slot = *self.index_of.entry(key).or_insert_with(|| {
                self.vertices.push(Point3::from(v.0.map(f64::from)));
                next
            });
        }
        self.triangles.push(tri);
        Ok(())
    }

    /// The merged corners and the triangles over them.
    fn into_buffers(self) -> Buffers {
        (self.vertices, self.triangles)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An ascii PLY header for `n_vertices` vertices with the given vertex property lines.
    fn ply_head(format: &str, vertex_props: &str, n_vertices: usize, face_prop: &str, n_faces: usize) -> String {
        format!(
            "ply\nformat {format} 1.0\ncomment made by a test\nelement vertex {n_vertices}\n{vertex_props}element face {n_faces}\n{face_prop}end_header\n"
        )
    }

    const XYZ: &str = "property float x\nproperty float y\nproperty float z\n";
    const FACE: &str = "property list uchar int vertex_indices\n";

    fn err(r: Result<Buffers, FormatError>) -> String {
        match r {
            Ok((v, t)) => panic!("accepted: {} vertices, {} triangles", v.len(), t.len()),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn ply_reads_any_numeric_coordinate_type_and_skips_other_elements_and_properties() {
        let text = "ply\nformat ascii 1.0\nobj_info scanner\nelement vertex 4\nproperty int x\nproperty double y\nproperty uchar z\n\
                    property uchar red\nproperty list uchar float extra\nelement face 2\nproperty uchar flags\n\
                    property list uchar uint vertex_index\nelement edge 1\nproperty int vertex1\nproperty int vertex2\nend_header\n\
                    -1 0.5 3 255 2 1.5 2.5\n1 0 0 0 0\n\n1 1 0 0 0\n0 1 0 7 1 9\n0 4 0 1 2 3\n1 3 2 1 0\n0 1\n";
        let (v, t) = read_ply(text.as_bytes()).unwrap();
        assert_eq!(v[0], Point3::new(-1.0, 0.5, 3.0));
        assert_eq!(v[3], Point3::new(0.0, 1.0, 0.0));
        assert_eq!(t, vec![[0, 1, 2], [0, 2, 3], [2, 1, 0]], "the quad is a fan from its first corner");
    }

    #[test]
    fn ply_binary_big_and_little_endian_read_the_same_numbers() {
        for (format, be) in [("binary_big_endian", true), ("binary_little_endian", false)] {
            let mut bytes = ply_head(
                format,
                "property double x\nproperty float y\nproperty short z\n",
                3,
                "property list uchar ushort vertex_indices\n",
                1,
            )
            .into_bytes();
            for (x, y, z) in [(0.25f64, -2.5f32, 7i16), (1.0, 0.0, -3), (0.0, 1.0, 0)] {
                if be {
                    bytes.extend(x.to_be_bytes().iter().chain(&y.to_be_bytes()).chain(&z.to_be_bytes()));
                } else {
                    bytes.extend(x.to_le_bytes().iter().chain(&y.to_le_bytes()).chain(&z.to_le_bytes()));
                }
            }
            bytes.push(3);
            for i in [0u16, 1, 2] {
                bytes.extend(if be { i.to_be_bytes() } else { i.to_le_bytes() });
            }
            let (v, t) = read_ply(&bytes).unwrap();
            assert_eq!(v, vec![Point3::new(0.25, -2.5, 7.0), Point3::new(1.0, 0.0, -3.0), Point3::new(0.0, 1.0, 0.0)], "{format}");
            assert_eq!(t, vec![[0, 1, 2]]);
            let e = err(read_ply(&bytes[..bytes.len() - 3]));
            assert!(e.starts_with("truncated: the file ends inside `face` 0 of 1 (byte "), "{format}: {e}");
        }
    }

    #[test]
    fn ply_errors_name_the_element_and_its_place() {
        let good = ply_head("ascii", XYZ, 3, FACE, 1) + "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
        assert!(read_ply(good.as_bytes()).is_ok());
        let cases: Vec<(String, &str)> = vec![
            (good.replace("3 0 1 2", "3 0 1 3"), "face 0 (line 14) references vertex 3 but the file has 3 vertices"),
            (good.replace("3 0 1 2", "3 0 -1 2"), "face 0 (line 14) references vertex -1"),
            (good.replace("3 0 1 2", "2 0 1"), "face 0 (line 14) has 2 corners"),
            (good.replace("1 0 0\n", "1 1e999 0\n"), "vertex 1 (line 12) has a non-finite coordinate (1, inf, 0)"),
            (good.replace("1 0 0\n", "1 nan 0\n"), "`vertex` 1 (line 12): Couldn't parse element line"),
            (good.replace("1 0 0\n", "1 zero 0\n"), "`vertex` 1 (line 12): "),
            (good.replace("3 0 1 2\n", ""), "truncated: the file ends inside `face` 0 of 1 (line 14)"),
            (good.replace("property float z\n", ""), "the PLY element `vertex` has no `z` property (it has: x, y)"),
            (good.replace("element vertex 3", "element point 3"), "declares no `vertex` element (it declares: point, face)"),
            (good.replace("vertex_indices", "corners"), "the PLY element `face` has no `vertex_indices` property (it has: corners)"),
            (
                good.replace("uchar int vertex_indices", "uchar float vertex_indices"),
                "`face.vertex_indices` is a List(UChar, Float); expected a list of integers",
            ),
            (good.replace("property float x", "property list uchar float x"), "`vertex.x` is a List"),
            (
                good.replace("element face 1", "element face 0").replace("3 0 1 2\n", ""),
                "the file has no faces (the PLY `face` element has 0 entries)",
            ),
            // Counts short of the file's: the entries past them are not dropped without a word.
            (good.clone() + "\n3 2 1 0\n", "line 16: data after the last element the header declares (7 more bytes)"),
            (
                good.replace("element vertex 3", "element vertex 3000000000"),
                "truncated: the file ends inside `vertex` 4 of 3000000000 (line 15)",
            ),
            (good.replace("format ascii", "format nonsense"), "cannot read the PLY header"),
            ("solid x\n".to_string(), "not a PLY file"),
        ];
        for (text, needle) in cases {
            let e = err(read_ply(text.as_bytes()));
            assert!(e.contains(needle), "expected `{needle}` in: {e}");
            assert!(!e.contains('\n'), "one line: {e}");
        }
        // Blank lines after the last entry are fine, and so is a line end after binary data;
        // anything else after binary data is not.
        assert!(read_ply((good.clone() + "\n  \n").as_bytes()).is_ok());
        let mut binary = ply_head("binary_little_endian", XYZ, 3, FACE, 1).into_bytes();
        for x in [0f32, 0., 0., 1., 0., 0., 0., 1., 0.] {
            binary.extend(x.to_le_bytes());
        }
        binary.push(3);
        for i in [0i32, 1, 2] {
            binary.extend(i.to_le_bytes());
        }
        assert!(read_ply(&binary).is_ok());
        assert!(read_ply(&[&binary[..], b"\n"].concat()).is_ok());
        let at = binary.len();
        let e = err(read_ply(&[&binary[..], &[3, 0, 0, 0, 0]].concat()));
        assert!(e.contains(&format!("byte {at}: data after the last element the header declares (5 more bytes)")), "{e}");
        let points = ply_head("ascii", XYZ, 1, "", 0).replace("element face 0\n", "") + "0 0 0\n";
        assert!(err(read_ply(points.as_bytes())).contains("declares no `face` element, only vertex: a point cloud"));
        assert_eq!(err(read_ply(b"")), "the file is empty");
    }

    #[test]
    fn ply_counts_beyond_the_file_end_at_the_file_not_in_an_allocation() {
        let mut bytes = ply_head("binary_little_endian", XYZ, 2_000_000_000, FACE, 1).into_bytes();
        bytes.extend([0u8; 36]);
        let e = err(read_ply(&bytes));
        assert!(e.starts_with("truncated: the file ends inside `vertex` 3 of 2000000000 (byte "), "{e}");
        // Entries without properties take no bytes: their count is held against the file's size.
        let mut bytes =
            ply_head("binary_little_endian", XYZ, 3, FACE, 1).replace("test\n", "test\nelement nothing 4000000000\n").into_bytes();
        bytes.extend([0u8; 36 + 13]);
        let e = err(read_ply(&bytes));
        assert!(e.contains("declares 4000000000 `nothing` entries of 0 bytes each, more than the 49 bytes that follow"), "{e}");
        // A face list claiming four billion corners ends at the file's end, not in an allocation.
        let mut bytes = ply_head("binary_little_endian", XYZ, 3, "property list uint int vertex_indices\n", 1).into_bytes();
        bytes.extend([0u8; 36]);
        bytes.extend(u32::MAX.to_le_bytes());
        bytes.extend([0u8; 12]);
        assert!(err(read_ply(&bytes)).starts_with("truncated: the file ends inside `face` 0 of 1"));
    }

    fn stl_binary(header: &[u8], facets: &[[[f32; 3]; 3]], count: u32) -> Vec<u8> {
        let mut b = vec![0u8; 80];
        b[..header.len()].copy_from_slice(header);
        b.extend(count.to_le_bytes());
        for f in facets {
            b.extend([0u8; 12]);
            for v in f {
                for c in v {
                    b.extend(c.to_le_bytes());
                }
            }
            b.extend([0u8; 2]);
        }
        b
    }

    const TWO: [[[f32; 3]; 3]; 2] =
        [[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, -0.0]]];

    #[test]
    fn stl_binary_is_told_by_its_size_even_when_it_starts_with_solid() {
        for header in [&b"binary"[..], b"solid but binary"] {
            let (v, t) = read_stl(&stl_binary(header, &TWO, 2)).unwrap();
            assert_eq!(v.len(), 4, "shared corners (and -0.0 with 0.0) merge");
            assert_eq!(t, vec![[0, 1, 2], [1, 3, 2]]);
            assert_eq!(v[3], Point3::new(1.0, 1.0, 0.0));
        }
        let e = err(read_stl(&stl_binary(b"solid", &TWO, 7)));
        assert!(e.contains("the header says 7 triangles, which take 84 + 50 × 7 = 434 bytes, but the file has 184 bytes"), "{e}");
        let e = err(read_stl(&stl_binary(b"x", &TWO, u32::MAX)));
        assert!(e.contains("the header says 4294967295 triangles"), "{e}");
        assert!(err(read_stl(&stl_binary(b"x", &[], 0))).contains("the binary STL header says 0 triangles"));
        let mut nan = TWO;
        nan[1][2][1] = f32::INFINITY;
        assert_eq!(err(read_stl(&stl_binary(b"x", &nan, 2))), "facet 1 (byte 134) has a non-finite coordinate (0, inf, -0)");
        assert!(err(read_stl(b"\x00\x01garbage")).contains("shorter than a binary STL header"));
        assert_eq!(err(read_stl(b"")), "the file is empty");
    }

    #[test]
    fn stl_ascii_accepts_a_bare_solid_line_and_names_the_bad_facet() {
        let facet = |a: &str, b: &str, c: &str| {
            format!("facet normal 0 0 1\n outer loop\n  vertex {a}\n  vertex {b}\n  vertex {c}\n endloop\nendfacet\n")
        };
        let text = format!("solid\r\n{}{}endsolid\n", facet("0 0 0", "1 0 0", "0 1 0"), facet("1 0 0", "1 1 0", "0 1 0"));
        let (v, t) = read_stl(text.as_bytes()).unwrap();
        assert_eq!((v.len(), t.len()), (4, 2));
        let e = err(read_stl(text.replace("1 1 0", "1 1").as_bytes()));
        assert!(e.starts_with("ascii STL, facet 1: "), "{e}");
        let e = err(read_stl(text.replace("endsolid\n", "").as_bytes()));
        assert!(e.starts_with("ascii STL, facet 2: ") && e.contains("EOF"), "{e}");
        assert!(err(read_stl(b"solid empty\nendsolid empty\n")).contains("the ascii STL has no facets"));
    }

    #[test]
    fn formats_follow_the_extension_in_any_case() {
        assert_eq!(MeshFormat::from_path(Path::new("a/b.PLY")), Some(MeshFormat::Ply));
        assert_eq!(MeshFormat::from_path(Path::new("b.Stl")), Some(MeshFormat::Stl));
        assert_eq!(MeshFormat::from_path(Path::new("b.obj")), Some(MeshFormat::Obj));
        assert_eq!(MeshFormat::from_path(Path::new("b.off")), None);
        assert_eq!(MeshFormat::from_path(Path::new("ply")), None);
    }
}
