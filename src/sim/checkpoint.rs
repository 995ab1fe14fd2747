//! Checkpoints: the whole solver state at a frame boundary, in bytes, so that a run cut off after a
//! checkpoint resumes bit for bit (the run writes them, `run --resume` reads them: [`crate::resume`]).
//!
//! # What is saved, and why
//!
//! A resumed run sets the scene up again (sampling, colliders, boundary particles, settings: all of
//! it a pure function of the scene and its meshes) and then overwrites the state below, so the
//! checkpoint holds exactly what a later step reads before it writes it. The list is
//! `Simulation::visit_state`, one line per field:
//!
//! | field | why it is saved |
//! |---|---|
//! | `position`, `velocity`, `temperature` | the state proper |
//! | `mass`, `material`, `object`, `id` | per particle, and reordered with it along the Morton curve every 64 steps, so the setup's order no longer holds |
//! | `rest_density`, `source_power_density`, `held` | per-particle arrays reordered with the particles (`source_power_density` was sampled at the start positions and cannot be recomputed from the current ones) |
//! | `viscosity` | in a Newtonian scene it is set once at setup from the initial temperatures and then only reordered, never recomputed; a non-Newtonian step recomputes it first (saved either way) |
//! | `viscous_acceleration` | the implicit viscosity solve's warm start: the previous step's viscous velocity change |
//! | `pressure` | the last step's, which [`super::Simulation::pressure`] reports until the next step |
//! | `time`, `frame`, `steps` | the clock; `steps` also decides when the next Morton reordering happens |
//! | `last_dt` | the divergence solve of the next step runs with the previous step's dt |
//! | `initial_thermal_energy`, `heat_in` | the energy balance reported in every later frame's statistics |
//!
//! Not saved, each because a step writes it before any read, or because setup rebuilds it:
//!
//! - settings, materials, object names, boundary particles and their grid, colliders, the setup
//!   report: from the scene (the checkpoint carries a fingerprint of them, checked on load);
//! - the neighbour grid and lists: rebuilt at the start of the next step (marked stale on load);
//! - every other [`super::scratch::Scratch`] array: density (stage 2), strain and rotation rates
//!   (stage 4), accelerations and the explicit viscous term (stage 7, every entry), heat rates and
//!   external power (stage 8), the DFSPH, CG and heat solver vectors (each solve fills them before reading; κ sums are zeroed, the heat solve starts
//!   from ΔT = 0), rigid clusters (found again every step in stage 6 before stage 7 reads them),
//!   the coincident-particle displacements, the fixed rows and the start-of-step copies;
//! - the per-frame solver counters: taken into the frame's statistics after every step, so zero at
//!   every frame boundary; the last frame's statistics are measured again from the loaded state;
//! - wall times and the thread pool.
//!
//! A field the list misses shows up as a resumed run whose clips differ from an uninterrupted one
//! (`tests/python/test_resume.py` compares every file byte for byte).
//!
//! # Layout (all integers and floats little-endian)
//!
//! ```text
//! magic        8 bytes  "VMCKPT\r\n"
//! version      u32      FORMAT_VERSION
//! frame        u32      the frame whose end state this is
//! setup        u32      CRC-32 of the freshly set-up state (particles and boundary)
//! identity     u32 length + UTF-8 JSON: the scene's resolved settings (SceneIdentity)
//! fields       u32 count, then per field: u8 name length, name, u8 element kind, u64 count, data
//! checksum     u32      CRC-32 of every byte before it
//! ```

use glam::Vec3;

use crate::scene::Scene;

use super::Simulation;

/// Bumped whenever the layout or the meaning of a field changes.
pub const FORMAT_VERSION: u32 = 3;

const MAGIC: [u8; 8] = *b"VMCKPT\r\n";

/// Problems reading or matching a checkpoint. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file could not be read, written or listed.
    #[error("checkpoint {}: {source}", path.display())]
    Io { path: std::path::PathBuf, source: std::io::Error },
    /// The bytes are not a checkpoint of this format: wrong magic, truncated, bad checksum.
    #[error("checkpoint {}: {reason}", path.display())]
    Corrupt { path: std::path::PathBuf, reason: String },
    /// Written by another format version.
    #[error("checkpoint {}: format version {found}, this build reads version {FORMAT_VERSION}", path.display())]
    Version { path: std::path::PathBuf, found: u32 },
    /// The scene's settings differ from the ones the checkpoint was written with.
    #[error("checkpoint {} was written for a different scene: {}", path.display(), differences.join("; "))]
    SceneChanged { path: std::path::PathBuf, differences: Vec<String> },
    /// Same settings, but the set-up particles or colliders differ (a mesh file changed).
    #[error("checkpoint {}: the scene's settings match but its particle setup differs (was a mesh file changed?)", path.display())]
    SetupChanged { path: std::path::PathBuf },
    /// A field is missing, of another type or length, or not known to this build.
    #[error("checkpoint {} field `{field}`: {reason}", path.display())]
    Field { path: std::path::PathBuf, field: String, reason: String },
}

/// The scene's resolved settings that decide the simulation, as canonical JSON: everything but
/// `[output]` (where and what is written does not change the physics) and `[solver] threads`
/// (results do not depend on the thread count). `[scene] frames` stays in: the rigid limit judges
/// creep over the animation time left.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SceneIdentity(String);

impl SceneIdentity {
    /// The identity of `scene` (with any run options already applied).
    pub fn of(scene: &Scene) -> Self {
        let mut value = serde_json::to_value(scene).expect("a scene serialises");
        if let Some(table) = value.as_object_mut() {
            table.remove("output");
            if let Some(solver) = table.get_mut("solver").and_then(|s| s.as_object_mut()) {
                solver.remove("threads");
            }
            table.insert("viscomelt".to_owned(), serde_json::Value::String(env!("CARGO_PKG_VERSION").to_owned()));
        }
        Self(value.to_string())
    }

    /// The differences from `other`, one `path: ours → theirs` line each (at most 12).
    fn differences(&self, written: &str) -> Vec<String> {
        let flatten = |text: &str| {
            let mut out = std::collections::BTreeMap::new();
            if let Ok(value) = serde_json::from_str::<serde_json::Value>(text) {
                flatten_json("", &value, &mut out);
            }
            out
        };
        let (now, then) = (flatten(&self.0), flatten(written));
        let mut keys: Vec<&String> = now.keys().chain(then.keys()).collect();
        keys.sort();
        keys.dedup();
        let shown = |v: Option<&String>| v.cloned().unwrap_or_else(|| "(unset)".to_owned());
        let mut differences: Vec<String> = keys
            .into_iter()
            .filter(|k| now.get(*k) != then.get(*k))
            .map(|k| format!("{k}: {} in the checkpoint, {} in the scene", shown(then.get(k)), shown(now.get(k))))
            .collect();
        if differences.len() > 12 {
            let more = differences.len() - 12;
            differences.truncate(12);
            differences.push(format!("and {more} more"));
        }
        if differences.is_empty() {
            differences.push("the settings differ in form".to_owned());
        }
        differences
    }
}

/// `material.0.jump_liquid = 10`-style leaves of a JSON value.
fn flatten_json(prefix: &str, value: &serde_json::Value, out: &mut std::collections::BTreeMap<String, String>) {
    let join = |key: &str| if prefix.is_empty() { key.to_owned() } else { format!("{prefix}.{key}") };
    match value {
        serde_json::Value::Object(map) => map.iter().for_each(|(k, v)| flatten_json(&join(k), v, out)),
        serde_json::Value::Array(items) if items.iter().any(|v| v.is_object()) => {
            items.iter().enumerate().for_each(|(i, v)| flatten_json(&join(&i.to_string()), v, out));
        }
        serde_json::Value::Null => {}
        _ => {
            out.insert(prefix.to_owned(), value.to_string());
        }
    }
}

/// A value a checkpoint can hold, with its little-endian encoding.
pub trait Element: Copy + Default {
    /// Tag written with each field.
    const KIND: u8;
    /// Encoded bytes per value.
    const SIZE: usize;
    /// Appends the encoding.
    fn put(self, out: &mut Vec<u8>);
    /// Decodes `SIZE` bytes.
    fn take(bytes: &[u8]) -> Self;
}

macro_rules! numeric_element {
    ($($t:ty => $kind:expr),*) => {$(
        impl Element for $t {
            const KIND: u8 = $kind;
            const SIZE: usize = std::mem::size_of::<$t>();
            fn put(self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
            fn take(bytes: &[u8]) -> Self {
                <$t>::from_le_bytes(bytes.try_into().expect("SIZE bytes"))
            }
        }
    )*};
}

numeric_element!(f32 => 1, f64 => 2, u16 => 3, u32 => 4, u64 => 5, i64 => 6);

impl Element for bool {
    const KIND: u8 = 7;
    const SIZE: usize = 1;
    fn put(self, out: &mut Vec<u8>) {
        out.push(u8::from(self));
    }
    fn take(bytes: &[u8]) -> Self {
        bytes[0] != 0
    }
}

impl Element for Vec3 {
    const KIND: u8 = 8;
    const SIZE: usize = 12;
    fn put(self, out: &mut Vec<u8>) {
        for c in self.to_array() {
            c.put(out);
        }
    }
    fn take(bytes: &[u8]) -> Self {
        Vec3::new(f32::take(&bytes[0..4]), f32::take(&bytes[4..8]), f32::take(&bytes[8..12]))
    }
}

/// Walks the state of a [`Simulation`] (`Simulation::visit_state`), either reading it out
/// ([`LOADS`](StateVisitor::LOADS) false) or loading it in.
pub trait StateVisitor {
    /// Whether the visit replaces the simulation's state.
    const LOADS: bool;
    /// A per-particle array (empty, or one value per particle, in the current particle order).
    fn particles<T: Element>(&mut self, name: &'static str, values: &mut Vec<T>) -> Result<(), CheckpointError>;
    /// One value.
    fn value<T: Element>(&mut self, name: &'static str, value: &mut T) -> Result<(), CheckpointError>;
}

/// Encodes the fields as they are visited.
#[derive(Default)]
struct Encoder {
    bytes: Vec<u8>,
    fields: u32,
}

impl Encoder {
    fn field<T: Element>(&mut self, name: &str, values: &[T]) {
        self.bytes.push(u8::try_from(name.len()).expect("short field names"));
        self.bytes.extend_from_slice(name.as_bytes());
        self.bytes.push(T::KIND);
        (values.len() as u64).put(&mut self.bytes);
        self.bytes.reserve(values.len() * T::SIZE);
        for &v in values {
            v.put(&mut self.bytes);
        }
        self.fields += 1;
    }
}

impl StateVisitor for Encoder {
    const LOADS: bool = false;
    fn particles<T: Element>(&mut self, name: &'static str, values: &mut Vec<T>) -> Result<(), CheckpointError> {
        self.field(name, values);
        Ok(())
    }
    fn value<T: Element>(&mut self, name: &'static str, value: &mut T) -> Result<(), CheckpointError> {
        self.field(name, std::slice::from_ref(value));
        Ok(())
    }
}

/// One field of a parsed checkpoint.
struct RawField<'a> {
    kind: u8,
    count: usize,
    data: &'a [u8],
    used: bool,
}

/// Loads fields from a parsed checkpoint into the visited state.
struct Decoder<'a> {
    path: &'a std::path::Path,
    fields: Vec<(String, RawField<'a>)>,
    particle_count: usize,
}

impl Decoder<'_> {
    fn take<T: Element>(&mut self, name: &str, per_particle: bool) -> Result<Vec<T>, CheckpointError> {
        let path = self.path;
        let error = |reason: String| CheckpointError::Field { path: path.to_path_buf(), field: name.to_owned(), reason };
        let Some((_, field)) = self.fields.iter_mut().find(|(n, _)| n == name) else {
            return Err(error("missing (written by another build?)".to_owned()));
        };
        if field.kind != T::KIND {
            return Err(error(format!("element kind {} where this build expects {}", field.kind, T::KIND)));
        }
        let expected = if per_particle { field.count == 0 || field.count == self.particle_count } else { field.count == 1 };
        if !expected {
            return Err(error(format!("{} values for {} particles", field.count, self.particle_count)));
        }
        field.used = true;
        Ok(field.data.chunks_exact(T::SIZE).map(T::take).collect())
    }
}

impl StateVisitor for Decoder<'_> {
    const LOADS: bool = true;
    fn particles<T: Element>(&mut self, name: &'static str, values: &mut Vec<T>) -> Result<(), CheckpointError> {
        *values = self.take(name, true)?;
        Ok(())
    }
    fn value<T: Element>(&mut self, name: &'static str, value: &mut T) -> Result<(), CheckpointError> {
        *value = self.take::<T>(name, false)?[0];
        Ok(())
    }
}

/// A little-endian reader over a checkpoint's bytes that reports truncation.
struct Cursor<'a> {
    bytes: &'a [u8],
    at: usize,
    path: &'a std::path::Path,
}

impl<'a> Cursor<'a> {
    fn bytes(&mut self, n: usize) -> Result<&'a [u8], CheckpointError> {
        let end = self.at.checked_add(n).filter(|&end| end <= self.bytes.len()).ok_or_else(|| CheckpointError::Corrupt {
            path: self.path.to_path_buf(),
            reason: format!("truncated at byte {}", self.at),
        })?;
        let slice = &self.bytes[self.at..end];
        self.at = end;
        Ok(slice)
    }
    fn read<T: Element>(&mut self) -> Result<T, CheckpointError> {
        Ok(T::take(self.bytes(T::SIZE)?))
    }
}

/// What a checkpoint's header says, without its fields.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CheckpointHeader {
    /// The frame whose end state it holds.
    pub frame: u32,
    /// [`Simulation::setup_fingerprint`] of the run that wrote it.
    pub setup: u32,
    /// The scene identity it was written with.
    identity: String,
}

/// A checkpoint's bytes checked for magic, version and checksum, split into header and fields.
struct Parsed<'a> {
    header: CheckpointHeader,
    fields: Vec<(String, RawField<'a>)>,
}

fn parse<'a>(bytes: &'a [u8], path: &'a std::path::Path) -> Result<Parsed<'a>, CheckpointError> {
    let corrupt = |reason: &str| CheckpointError::Corrupt { path: path.to_path_buf(), reason: reason.to_owned() };
    if bytes.len() < MAGIC.len() + 4 || bytes[..MAGIC.len()] != MAGIC {
        return Err(corrupt("not a viscomelt checkpoint (no magic number)"));
    }
    let version = u32::take(&bytes[8..12]);
    if version != FORMAT_VERSION {
        return Err(CheckpointError::Version { path: path.to_path_buf(), found: version });
    }
    let (body, trailer) = bytes.split_at(bytes.len() - 4);
    if crc32fast::hash(body) != u32::take(trailer) {
        return Err(corrupt("checksum mismatch (a damaged or partly written file)"));
    }
    let mut cursor = Cursor { bytes: body, at: 12, path };
    let frame = cursor.read::<u32>()?;
    let setup = cursor.read::<u32>()?;
    let identity_length = cursor.read::<u32>()? as usize;
    let identity = String::from_utf8(cursor.bytes(identity_length)?.to_vec()).map_err(|_| corrupt("the scene identity is not UTF-8"))?;
    let count = cursor.read::<u32>()?;
    let mut fields = Vec::with_capacity(count as usize);
    for _ in 0..count {
        let name_length = cursor.bytes(1)?[0] as usize;
        let name = String::from_utf8(cursor.bytes(name_length)?.to_vec()).map_err(|_| corrupt("a field name is not UTF-8"))?;
        let kind = cursor.bytes(1)?[0];
        let values = usize::try_from(cursor.read::<u64>()?).map_err(|_| corrupt("a field count overflows"))?;
        let size = match kind {
            1 => f32::SIZE,
            2 => f64::SIZE,
            3 => u16::SIZE,
            4 => u32::SIZE,
            5 => u64::SIZE,
            6 => i64::SIZE,
            7 => bool::SIZE,
            8 => Vec3::SIZE,
            _ => return Err(corrupt(&format!("field `{name}` has unknown element kind {kind}"))),
        };
        let data = cursor.bytes(values.checked_mul(size).ok_or_else(|| corrupt("a field size overflows"))?)?;
        fields.push((name, RawField { kind, count: values, data, used: false }));
    }
    if cursor.at != body.len() {
        return Err(corrupt("bytes after the last field"));
    }
    Ok(Parsed { header: CheckpointHeader { frame, setup, identity }, fields })
}

/// Reads only the header of `bytes` (checked: magic, version, checksum).
pub fn read_header(bytes: &[u8], path: &std::path::Path) -> Result<CheckpointHeader, CheckpointError> {
    parse(bytes, path).map(|parsed| parsed.header)
}

impl Simulation {
    /// CRC-32 of the state as set up (call it before the first step): the particles in their
    /// initial order and the boundary particles. Two set-ups of one scene give the same value;
    /// a changed mesh file gives another.
    pub fn setup_fingerprint(&mut self) -> u32 {
        let mut encoder = Encoder::default();
        self.visit_state(&mut encoder).expect("encoding cannot fail");
        let boundary = self.boundary();
        encoder.field("boundary_position", &boundary.position);
        encoder.field("boundary_volume", &boundary.volume);
        encoder.field("boundary_collider", &boundary.collider);
        crc32fast::hash(&encoder.bytes)
    }

    /// The checkpoint of the current state (a frame boundary) for a run of the scene with
    /// `identity`, set up with fingerprint `setup`.
    pub fn encode_checkpoint(&mut self, identity: &SceneIdentity, setup: u32) -> Vec<u8> {
        let mut encoder = Encoder::default();
        self.visit_state(&mut encoder).expect("encoding cannot fail");
        let mut out = Vec::with_capacity(encoder.bytes.len() + identity.0.len() + 64);
        out.extend_from_slice(&MAGIC);
        FORMAT_VERSION.put(&mut out);
        self.clock().frame.put(&mut out);
        setup.put(&mut out);
        (identity.0.len() as u32).put(&mut out);
        out.extend_from_slice(identity.0.as_bytes());
        encoder.fields.put(&mut out);
        out.extend_from_slice(&encoder.bytes);
        crc32fast::hash(&out).put(&mut out);
        out
    }

    /// Replaces the state of this freshly set-up simulation with the checkpoint in `bytes` (read
    /// from `path`, named in errors), after checking that it was written for the scene with
    /// `identity` and the same setup. Returns the checkpoint's frame. On an error the simulation
    /// may be half loaded: set it up again.
    pub fn restore_checkpoint(&mut self, bytes: &[u8], path: &std::path::Path, identity: &SceneIdentity) -> Result<u32, CheckpointError> {
        let parsed = parse(bytes, path)?;
        if parsed.header.identity != identity.0 {
            return Err(CheckpointError::SceneChanged { path: path.to_path_buf(), differences: identity.differences(&parsed.header.identity) });
        }
        if parsed.header.setup != self.setup_fingerprint() {
            return Err(CheckpointError::SetupChanged { path: path.to_path_buf() });
        }
        let mut decoder = Decoder { path, fields: parsed.fields, particle_count: self.particles().len() };
        self.visit_state(&mut decoder)?;
        if let Some((name, _)) = decoder.fields.iter().find(|(_, f)| !f.used) {
            return Err(CheckpointError::Field { path: path.to_path_buf(), field: name.clone(), reason: "not known to this build".to_owned() });
        }
        Ok(parsed.header.frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wax_block(extra: &str) -> Scene {
        let text = format!(
            "[scene]\nparticle_spacing = 0.02\nframes = 3\n[[material]]\nname = \"wax\"\npreset = \"paraffin_wax\"\n{extra}\n[[object]]\nname = \"b\"\nmaterial = \"wax\"\nprimitive = {{ box = {{ min = [0,0,0], max = [0.1,0.1,0.1] }} }}\ntemperature = {{ uniform = 80.0 }}\n[[collider]]\nground = {{ height = 0.0 }}\n"
        );
        crate::scene::from_toml_str(&text, crate::scene::SceneSource::default()).unwrap()
    }

    #[test]
    fn a_checkpoint_round_trips_and_names_what_a_changed_scene_changed() {
        let scene = wax_block("");
        let identity = SceneIdentity::of(&scene);
        let mut simulation = Simulation::new(&scene).unwrap();
        let setup = simulation.setup_fingerprint();
        simulation.advance_frame().unwrap();
        let bytes = simulation.encode_checkpoint(&identity, setup);
        let path = std::path::Path::new("melt.0002.ckpt");
        assert_eq!(read_header(&bytes, path).unwrap().frame, 2);

        let mut resumed = Simulation::new(&scene).unwrap();
        assert_eq!(resumed.restore_checkpoint(&bytes, path, &identity).unwrap(), 2);
        assert_eq!(resumed.encode_checkpoint(&identity, setup), bytes);

        let changed = wax_block("jump_liquid = 100.0");
        let mut other = Simulation::new(&changed).unwrap();
        let message = other.restore_checkpoint(&bytes, path, &SceneIdentity::of(&changed)).unwrap_err().to_string();
        assert!(message.contains("melt.0002.ckpt") && message.contains("material.0.jump_liquid: (unset) in the checkpoint, 100.0 in the scene"), "{message}");

        let mut damaged = bytes.clone();
        damaged[40] ^= 1;
        let message = resumed.restore_checkpoint(&damaged, path, &identity).unwrap_err().to_string();
        assert!(message.contains("checksum mismatch"), "{message}");
        let message = resumed.restore_checkpoint(&bytes[..bytes.len() / 2], path, &identity).unwrap_err().to_string();
        assert!(message.contains("checksum mismatch"), "{message}");
    }

    #[test]
    fn output_settings_and_threads_are_not_part_of_the_identity() {
        let base = SceneIdentity::of(&wax_block(""));
        let mut moved = wax_block("");
        moved.output.dir = "elsewhere".into();
        moved.solver.threads = 1;
        assert_eq!(SceneIdentity::of(&moved), base);
        moved.scene.frames = 4;
        assert_ne!(SceneIdentity::of(&moved), base);
    }
}
