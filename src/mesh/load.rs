//! Mesh file import: OBJ and OFF (own parsers), PLY (ply-rs-bw, behind a guard on its header's counts) and
//! STL (stl_io, behind a guard on the binary triangle count).
//!
//! The whole file is read into memory first, so an empty file, binary garbage or a truncated file
//! becomes a [`MeshError`] naming the file, never a panic. Polygons are fan-triangulated.

use std::path::Path;

use glam::Vec3;
use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{Property, PropertyAccess, PropertyAccessResult};

use super::{MeshError, TriMesh};

/// Reads a triangle mesh from `path`, choosing the format by extension (case-insensitive):
///
/// * `.obj`: Wavefront OBJ ([`load_obj`]); all objects and groups merged, polygons fan-triangulated,
///   points and lines ignored, materials not read.
/// * `.ply`: ascii or binary PLY via ply-rs-bw; `vertex` (x, y, z) and `face` (`vertex_indices` or
///   `vertex_index`) elements; a per-vertex scalar named `temperature` goes to
///   [`TriMesh::vertex_values`].
/// * `.stl`: ascii or binary STL via stl_io; coincident corners are welded (exact bit match), so the
///   mesh has connectivity.
/// * `.off`: Object File Format (also COFF/NOFF/STOFF headers): `#` comments, polygons
///   fan-triangulated, per-vertex and per-face colours ignored.
///
/// The result passes the checks of [`TriMesh::from_arrays`].
pub fn load(path: &Path) -> Result<TriMesh, MeshError> {
    let bytes = std::fs::read(path).map_err(|error| MeshError::Io {
        path: path.to_path_buf(),
        error,
    })?;
    load_bytes(path, &bytes)
}

/// Parses a mesh file's contents already in memory (an embedded asset, a DCC upload); `path`
/// chooses the format by its extension, exactly as [`load`] does, and names the mesh in errors.
pub fn load_bytes(path: &Path, bytes: &[u8]) -> Result<TriMesh, MeshError> {
    let extension = path
        .extension()
        .map(|extension| extension.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let reader = match extension.as_str() {
        "obj" => load_obj,
        "ply" => load_ply,
        "stl" => load_stl,
        "off" => load_off,
        _ => {
            return Err(MeshError::UnsupportedFormat {
                path: path.to_path_buf(),
                extension,
            });
        }
    };
    if bytes.iter().all(u8::is_ascii_whitespace) {
        return Err(MeshError::Empty {
            path: Some(path.to_path_buf()),
        });
    }
    reader(path, bytes)
}

fn parse_error(path: &Path, line: Option<usize>, detail: impl Into<String>) -> MeshError {
    MeshError::Parse {
        path: path.to_path_buf(),
        line,
        detail: detail.into(),
    }
}

/// Triangles of polygons fan-triangulated as they are read, each index checked against the vertex
/// count, so that no per-polygon list is kept (a file of empty or huge polygons costs what it holds).
struct FanTriangles<'a> {
    path: &'a Path,
    vertex_count: usize,
    triangles: Vec<[u32; 3]>,
    /// Polygons with fewer than three corners (no area).
    skipped: usize,
    /// Polygons pushed so far: the index of the next one in the file.
    polygons: usize,
}

impl<'a> FanTriangles<'a> {
    fn new(path: &'a Path, vertex_count: usize) -> Self {
        Self { path, vertex_count, triangles: Vec::new(), skipped: 0, polygons: 0 }
    }

    /// Adds one polygon's corners; an index that is negative or not below the vertex count is an
    /// error naming the polygon's index in the file.
    fn push(&mut self, corners: impl IntoIterator<Item = i64>) -> Result<(), MeshError> {
        let face = self.polygons;
        self.polygons += 1;
        let (mut first, mut previous, mut count) = (0, 0, 0usize);
        for index in corners {
            let checked = usize::try_from(index).ok().filter(|&i| i < self.vertex_count).ok_or(MeshError::IndexOutOfRange {
                path: Some(self.path.to_path_buf()),
                face,
                index,
                vertex_count: self.vertex_count,
            })? as u32;
            match count {
                0 => first = checked,
                1 => {}
                _ => self.triangles.push([first, previous, checked]),
            }
            previous = checked;
            count += 1;
        }
        if count < 3 {
            self.skipped += 1;
        }
        Ok(())
    }

    /// The validated mesh over `vertices`.
    fn into_mesh(self, vertices: Vec<Vec3>) -> Result<TriMesh, MeshError> {
        let mut mesh = TriMesh::from_arrays(vertices, self.triangles, Some(self.path.to_path_buf()))?;
        // Faces with fewer than three corners have no area; count them with the dropped degenerates.
        mesh.dropped_degenerate += self.skipped;
        Ok(mesh)
    }
}

/// Text of a text format, or an error naming the first byte that is not UTF-8.
fn text_of<'a>(path: &Path, format: &str, bytes: &'a [u8]) -> Result<&'a str, MeshError> {
    std::str::from_utf8(bytes).map_err(|error| {
        parse_error(path, None, format!("{format}: not a text file (invalid UTF-8 at byte {})", error.valid_up_to()))
    })
}

/// Wavefront OBJ, the subset that carries a solid: `v x y z [w …]` positions and `f` polygons whose
/// corners are `v`, `v/vt`, `v//vn` or `v/vt/vn` (1-based, or negative: relative to the positions read
/// so far); texture coordinates, normals, groups, objects, materials, smoothing groups, points, lines and
/// unknown statements are skipped, and a `\` at the end of a line continues it. One vertex numbering
/// for the whole file, so shared corners stay shared across groups and objects.
///
/// Our own parser rather than tobj's: tobj multiplies texture and normal indices unchecked (`vt * 2`,
/// `vn * 3`), so an index like `-13` with no such entry overflows (a panic with overflow checks, a wrong
/// index without), and it copies vertices per object.
fn load_obj(path: &Path, bytes: &[u8]) -> Result<TriMesh, MeshError> {
    let text = text_of(path, "OBJ", bytes)?;
    let error = |line: usize, detail: String| parse_error(path, Some(line), format!("OBJ: {detail}"));
    let vertex_count = obj_statements(text).filter(|(_, statement)| statement.split_whitespace().next() == Some("v")).count();

    let mut vertices = Vec::with_capacity(vertex_count);
    let mut fan = FanTriangles::new(path, vertex_count);
    let mut polygon = Vec::new();
    for (line, statement) in obj_statements(text) {
        let line = &line;
        let mut words = statement.split_whitespace();
        match words.next() {
            Some("v") => {
                let mut coordinates = [0.0f32; 3];
                for coordinate in &mut coordinates {
                    *coordinate = words
                        .next()
                        .and_then(|word| word.parse::<f32>().ok())
                        .ok_or_else(|| error(*line, format!("vertex {}: expected x y z, found `{}`", vertices.len() + 1, statement.trim())))?;
                }
                vertices.push(Vec3::from_array(coordinates));
            }
            Some("f") => {
                polygon.clear();
                for corner in words {
                    let position = corner.split('/').next().unwrap_or("");
                    let index: i64 = position
                        .parse()
                        .map_err(|_| error(*line, format!("face corner `{corner}`: the vertex index is not an integer")))?;
                    // 1-based, or relative to the vertices read so far; 0 is no vertex.
                    let resolved = match index {
                        0 => return Err(error(*line, format!("face corner `{corner}`: vertex indices start at 1"))),
                        positive if positive > 0 => positive - 1,
                        negative => vertices.len() as i64 + negative,
                    };
                    polygon.push(resolved);
                }
                fan.push(polygon.iter().copied())?;
            }
            _ => {}
        }
    }
    fan.into_mesh(vertices)
}

/// PLY `vertex` element: position and the optional temperature.
struct PlyVertex {
    position: [f32; 3],
    temperature: f32,
}

impl PropertyAccess for PlyVertex {
    fn new() -> Self {
        Self {
            position: [f32::NAN; 3],
            temperature: f32::NAN,
        }
    }

    fn set_property(&mut self, name: &str, property: Property) -> PropertyAccessResult {
        let slot = match name {
            "x" => &mut self.position[0],
            "y" => &mut self.position[1],
            "z" => &mut self.position[2],
            "temperature" => &mut self.temperature,
            _ => return PropertyAccessResult::Ignored,
        };
        match property.to_f32_lossy() {
            Some(value) => {
                *slot = value;
                PropertyAccessResult::Set
            }
            None => PropertyAccessResult::UnsupportedType,
        }
    }
}

/// PLY `face` element: the vertex index list (signed, so negative indices can be reported).
struct PlyFace {
    indices: Vec<i64>,
}

impl PropertyAccess for PlyFace {
    fn new() -> Self {
        Self {
            indices: Vec::new(),
        }
    }

    fn set_property(&mut self, name: &str, property: Property) -> PropertyAccessResult {
        if name != "vertex_indices" && name != "vertex_index" {
            return PropertyAccessResult::Ignored;
        }
        self.indices = match property {
            Property::ListChar(list) => list.into_iter().map(i64::from).collect(),
            Property::ListUChar(list) => list.into_iter().map(i64::from).collect(),
            Property::ListShort(list) => list.into_iter().map(i64::from).collect(),
            Property::ListUShort(list) => list.into_iter().map(i64::from).collect(),
            Property::ListInt(list) => list.into_iter().map(i64::from).collect(),
            Property::ListUInt(list) => list.into_iter().map(i64::from).collect(),
            _ => return PropertyAccessResult::UnsupportedType,
        };
        PropertyAccessResult::Set
    }
}

/// Any other PLY element: read past and dropped.
struct PlyIgnored;

impl PropertyAccess for PlyIgnored {
    fn new() -> Self {
        PlyIgnored
    }
}

fn load_ply(path: &Path, bytes: &[u8]) -> Result<TriMesh, MeshError> {
    let ply_error = |error: ply_rs_bw::parser::ParseError| {
        parse_error(path, error.line(), format!("PLY: {error}"))
    };
    let vertex_parser = Parser::<PlyVertex>::new();
    let face_parser = Parser::<PlyFace>::new();
    let ignored_parser = Parser::<PlyIgnored>::new();
    let mut reader = Reader::new(bytes);
    let header = vertex_parser.read_header(&mut reader).map_err(ply_error)?;
    check_ply_counts(path, &header, reader.get_ref().len())?;

    let vertex_element = header
        .elements
        .get("vertex")
        .ok_or_else(|| parse_error(path, None, "PLY: no `vertex` element"))?;
    for axis in ["x", "y", "z"] {
        if !vertex_element.properties.contains_key(axis) {
            return Err(parse_error(
                path,
                None,
                format!("PLY: vertex element has no `{axis}` property"),
            ));
        }
    }
    let has_temperature = vertex_element.properties.contains_key("temperature");
    let face_element = header.elements.get("face").ok_or(MeshError::Empty {
        path: Some(path.to_path_buf()),
    })?;
    if !face_element.properties.contains_key("vertex_indices")
        && !face_element.properties.contains_key("vertex_index")
    {
        return Err(parse_error(
            path,
            None,
            "PLY: face element has no `vertex_indices` list",
        ));
    }

    let mut vertices = None;
    let mut faces = None;
    for (name, element) in &header.elements {
        match name.as_str() {
            "vertex" => {
                vertices = Some(
                    vertex_parser
                        .read_payload_for_element(&mut reader, element, &header)
                        .map_err(ply_error)?,
                );
            }
            "face" => {
                faces = Some(
                    face_parser
                        .read_payload_for_element(&mut reader, element, &header)
                        .map_err(ply_error)?,
                );
            }
            _ => {
                ignored_parser
                    .read_payload_for_element(&mut reader, element, &header)
                    .map_err(ply_error)?;
            }
        }
        if vertices.is_some() && faces.is_some() {
            break;
        }
    }
    let (Some(vertices), Some(faces)) = (vertices, faces) else {
        return Err(parse_error(path, None, "PLY: vertex or face data missing"));
    };
    let mut fan = FanTriangles::new(path, vertices.len());
    for face in faces {
        fan.push(face.indices)?;
    }
    let temperatures: Option<Vec<f32>> =
        has_temperature.then(|| vertices.iter().map(|vertex| vertex.temperature).collect());
    let positions = vertices
        .iter()
        .map(|vertex| Vec3::from_array(vertex.position))
        .collect();
    let mut mesh = fan.into_mesh(positions)?;
    if let Some(temperatures) = temperatures {
        mesh.set_vertex_values(temperatures)?;
    }
    Ok(mesh)
}

/// The statements of OBJ text with their (first) line numbers: comments cut, lines ending in `\\` joined
/// with the next. Borrowed from the text except where lines were joined.
fn obj_statements(text: &str) -> impl Iterator<Item = (usize, std::borrow::Cow<'_, str>)> {
    fn uncommented(line: &str) -> &str {
        line.split('#').next().unwrap_or("")
    }
    let mut lines = text.lines().enumerate();
    std::iter::from_fn(move || {
        let (index, first) = lines.next()?;
        let mut statement = std::borrow::Cow::Borrowed(uncommented(first));
        while let Some(body) = statement.trim_end().strip_suffix('\\') {
            let mut joined = body.to_owned();
            joined.push(' ');
            let Some((_, next)) = lines.next() else {
                statement = joined.into();
                break;
            };
            joined.push_str(uncommented(next));
            statement = joined.into();
        }
        Some((index + 1, statement))
    })
}

/// Refuses a PLY header whose element counts need more bytes than follow it, before ply-rs-bw reads (and
/// reserves for) them: each element takes at least one byte, in binary the sum of its scalars and list
/// counts, in ascii a digit and a separator per property. So the work and the memory of the payload are
/// bounded by the file's size, whatever the header claims (an element with no properties is otherwise
/// read `count` times from no bytes at all).
fn check_ply_counts(path: &Path, header: &ply_rs_bw::ply::Header, payload_bytes: usize) -> Result<(), MeshError> {
    use ply_rs_bw::ply::{Encoding, PropertyType, ScalarType};
    let scalar_bytes = |scalar: &ScalarType| match scalar {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    };
    let mut needed = 0usize;
    for (name, element) in &header.elements {
        let per_element = match header.encoding {
            Encoding::Ascii => 2 * element.properties.len(),
            Encoding::BinaryBigEndian | Encoding::BinaryLittleEndian => element
                .properties
                .values()
                .map(|property| match &property.data_type {
                    PropertyType::Scalar(scalar) | PropertyType::List(scalar, _) => scalar_bytes(scalar),
                })
                .sum(),
        }
        .max(1);
        needed = element.count.checked_mul(per_element).and_then(|bytes| bytes.checked_add(needed)).unwrap_or(usize::MAX);
        if needed > payload_bytes {
            return Err(parse_error(
                path,
                None,
                format!(
                    "PLY: the header declares {} `{name}` elements (at least {per_element} bytes each), more than the {payload_bytes} bytes after the header hold",
                    element.count
                ),
            ));
        }
    }
    Ok(())
}

/// Size of a binary STL: 80-byte header, u32 count, 50 bytes per triangle.
const STL_HEADER: usize = 84;
const STL_TRIANGLE: usize = 50;

fn load_stl(path: &Path, bytes: &[u8]) -> Result<TriMesh, MeshError> {
    let declared = bytes
        .get(80..84)
        .map(|count| u32::from_le_bytes([count[0], count[1], count[2], count[3]]) as usize);
    let binary_size =
        declared.map(|count| STL_HEADER.saturating_add(count.saturating_mul(STL_TRIANGLE)));
    let starts_like_ascii = bytes.trim_ascii_start().starts_with(b"solid");
    // Binary files may start with "solid" too: a file of exactly the binary size is binary.
    let is_binary = binary_size == Some(bytes.len()) || !starts_like_ascii;
    let mut data = bytes.to_vec();
    if is_binary {
        let (Some(declared), Some(binary_size)) = (declared, binary_size) else {
            return Err(parse_error(
                path,
                None,
                format!(
                    "not an STL file: binary STL needs at least {STL_HEADER} bytes, the file has {}",
                    bytes.len()
                ),
            ));
        };
        if binary_size > bytes.len() {
            return Err(parse_error(
                path,
                None,
                format!(
                    "not an STL file or truncated: binary header declares {declared} triangles \
                 ({binary_size} bytes), the file has {} bytes",
                    bytes.len()
                ),
            ));
        }
        // stl_io picks ascii for any header starting with "solid "; the header text is unused.
        data[..5].copy_from_slice(b"SOLID");
    } else {
        // stl_io wants "solid " with a space; a bare "solid" line is valid STL too.
        let start = bytes.len() - bytes.trim_ascii_start().len();
        data.drain(..start);
        if data.get(5).is_none_or(|&byte| byte != b' ') {
            data.insert(5, b' ');
        }
    }
    let kind = if is_binary { "binary" } else { "ascii" };
    let indexed = stl_io::read_stl(&mut std::io::Cursor::new(data))
        .map_err(|error| parse_error(path, None, format!("{kind} STL: {error}")))?;
    let vertices = indexed
        .vertices
        .iter()
        .map(|vertex| Vec3::from_array(vertex.0))
        .collect();
    let triangles = indexed
        .faces
        .iter()
        .map(|face| face.vertices.map(|index| index as u32))
        .collect();
    TriMesh::from_arrays(vertices, triangles, Some(path.to_path_buf()))
}

fn load_off(path: &Path, bytes: &[u8]) -> Result<TriMesh, MeshError> {
    let text = text_of(path, "OFF", bytes)?;
    let (vertices, fan) = parse_off(path, text)?;
    fan.into_mesh(vertices)
}

/// Parses OFF text into vertices and fan-triangulated polygons. Line-based, as colours after the
/// indices make the format ambiguous otherwise.
fn parse_off<'a>(path: &'a Path, text: &str) -> Result<(Vec<Vec3>, FanTriangles<'a>), MeshError> {
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(number, line)| (number + 1, line.split('#').next().unwrap_or("").trim()))
        .filter(|(_, line)| !line.is_empty());
    let error =
        |line: usize, detail: String| parse_error(path, Some(line), format!("OFF: {detail}"));
    let last_line = text.lines().count();

    let (mut line_number, mut line) = lines.next().ok_or(MeshError::Empty {
        path: Some(path.to_path_buf()),
    })?;
    let mut tokens = line.split_whitespace();
    // Header: OFF with optional prefixes (ST, C, N, 4, n); it may carry the counts on the same line.
    if let Some(first) = tokens.clone().next().filter(|word| word.ends_with("OFF")) {
        tokens.next();
        if first.starts_with('4') || first.starts_with('n') {
            return Err(error(
                line_number,
                format!("`{first}`: only 3-dimensional OFF is supported"),
            ));
        }
        if tokens.clone().next() == Some("BINARY") {
            return Err(error(line_number, "binary OFF is not supported".to_owned()));
        }
        if tokens.clone().next().is_none() {
            (line_number, line) = lines
                .next()
                .ok_or_else(|| error(line_number, "missing vertex and face counts".to_owned()))?;
            tokens = line.split_whitespace();
        }
    }
    let counts: Vec<usize> = tokens
        .take(2)
        .map(|word| word.parse::<usize>())
        .collect::<Result<_, _>>()
        .map_err(|_| {
            error(
                line_number,
                format!("expected vertex and face counts, found `{line}`"),
            )
        })?;
    let [vertex_count, face_count] = counts[..] else {
        return Err(error(
            line_number,
            format!("expected vertex and face counts, found `{line}`"),
        ));
    };
    // A hostile count must not reserve more than the text could hold (≥ 6 bytes per vertex line).
    let mut vertices = Vec::with_capacity(vertex_count.min(text.len() / 6));
    for index in 0..vertex_count {
        let (line_number, line) = lines.next().ok_or_else(|| {
            error(
                last_line,
                format!("file ends after {index} of {vertex_count} vertices"),
            )
        })?;
        let mut coordinates = [0.0f32; 3];
        let mut words = line.split_whitespace();
        for coordinate in &mut coordinates {
            *coordinate = words
                .next()
                .and_then(|word| word.parse::<f32>().ok())
                .ok_or_else(|| {
                    error(
                        line_number,
                        format!("vertex {index}: expected x y z, found `{line}`"),
                    )
                })?;
        }
        vertices.push(Vec3::from_array(coordinates));
    }
    let mut fan = FanTriangles::new(path, vertices.len());
    // One polygon's indices at a time, so the buffer is as long as the longest face line.
    let mut polygon = Vec::new();
    for face in 0..face_count {
        let (line_number, line) = lines.next().ok_or_else(|| {
            error(
                last_line,
                format!("file ends after {face} of {face_count} faces"),
            )
        })?;
        let mut words = line.split_whitespace();
        let corners = words
            .next()
            .and_then(|word| word.parse::<usize>().ok())
            .ok_or_else(|| {
                error(
                    line_number,
                    format!("face {face}: expected a corner count, found `{line}`"),
                )
            })?;
        let short = || error(line_number, format!("face {face}: expected {corners} vertex indices, found `{line}`"));
        polygon.clear();
        for word in words.by_ref().take(corners) {
            polygon.push(word.parse::<i64>().map_err(|_| short())?);
        }
        if polygon.len() != corners {
            return Err(short());
        }
        fan.push(polygon.iter().copied())?;
    }
    Ok((vertices, fan))
}

#[cfg(test)]
pub(super) fn parse_off_text(text: &str) -> Result<(Vec<Vec3>, Vec<[u32; 3]>), MeshError> {
    parse_off(Path::new("test.off"), text).map(|(vertices, fan)| (vertices, fan.triangles))
}
