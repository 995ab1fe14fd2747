//! Reading a layer back, from either encoding, into [`LayerData`]: every spec's path, type and
//! fields with owned values. The decoders read what viscomelt's encoders write (and the same
//! constructs from other writers); anything else is reported as [`FieldValue::Unsupported`] or as an
//! error naming the file. Malformed input is an error, never a panic, and nothing is allocated beyond
//! what the file's size can describe.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A decoded field value.
#[derive(Debug, Clone, PartialEq)]
pub enum FieldValue {
    /// `bool`.
    Bool(bool),
    /// `int`, `int64` and the other integer scalars.
    Int(i64),
    /// `double` or `float`.
    Double(f64),
    /// `token`.
    Token(String),
    /// `string`.
    String(String),
    /// `asset`.
    Asset(String),
    /// `specifier` (0 def, 1 over, 2 class).
    Specifier(u32),
    /// `variability` (0 varying, 1 uniform).
    Variability(u32),
    /// A list of tokens (`primChildren`, `properties`).
    TokenVector(Vec<String>),
    /// The target paths of a relationship (explicit, added, prepended and appended items).
    Paths(Vec<String>),
    /// `dictionary`.
    Dictionary(Vec<(String, FieldValue)>),
    /// `float[]`.
    Floats(Vec<f32>),
    /// `double[]`, or the times of time samples.
    Doubles(Vec<f64>),
    /// `int[]`.
    Ints(Vec<i32>),
    /// `int64[]`.
    Int64s(Vec<i64>),
    /// `float3[]`, `point3f[]`, `vector3f[]`, ...
    Vec3fs(Vec<[f32; 3]>),
    /// `double2[]`.
    Vec2ds(Vec<[f64; 2]>),
    /// `asset[]`.
    Assets(Vec<String>),
    /// `token[]`.
    Tokens(Vec<String>),
    /// `timeSamples`: (time, value), in the file's order.
    TimeSamples(Vec<(f64, FieldValue)>),
    /// A value of a type this reader does not decode, with the type in words.
    Unsupported(String),
}

impl FieldValue {
    /// The value as a number, if it is one.
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            FieldValue::Double(x) => Some(*x),
            FieldValue::Int(i) => Some(*i as f64),
            _ => None,
        }
    }

    /// The text of a token, string or asset value.
    pub fn as_str(&self) -> Option<&str> {
        match self {
            FieldValue::Token(s) | FieldValue::String(s) | FieldValue::Asset(s) => Some(s),
            _ => None,
        }
    }

    /// The entry `key` of a dictionary value.
    pub fn entry(&self, key: &str) -> Option<&FieldValue> {
        match self {
            FieldValue::Dictionary(entries) => entries.iter().find(|(k, _)| k == key).map(|(_, v)| v),
            _ => None,
        }
    }
}

/// What kind of object a spec describes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpecType {
    /// The layer itself (path `/`): layer metadata and the root prims.
    PseudoRoot,
    /// A prim.
    Prim,
    /// An attribute.
    Attribute,
    /// A relationship.
    Relationship,
    /// Another kind of spec, by the format's number.
    Other(u32),
}

/// One spec: its type and fields.
#[derive(Debug, Clone, PartialEq)]
pub struct Spec {
    /// What the spec describes.
    pub spec_type: SpecType,
    /// Its fields by name, in the file's order.
    pub fields: Vec<(String, FieldValue)>,
}

impl Spec {
    /// The field `name`.
    pub fn field(&self, name: &str) -> Option<&FieldValue> {
        self.fields.iter().find(|(n, _)| n == name).map(|(_, v)| v)
    }
}

/// A decoded layer: specs by path (`/`, `/World`, `/World/block.points`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LayerData {
    /// Every spec by its path text.
    pub specs: BTreeMap<String, Spec>,
}

impl LayerData {
    /// The spec at `path`.
    pub fn spec(&self, path: &str) -> Option<&Spec> {
        self.specs.get(path)
    }

    /// The field `name` of the spec at `path`.
    pub fn field(&self, path: &str, name: &str) -> Option<&FieldValue> {
        self.spec(path)?.field(name)
    }

    /// The names of the prims below `path` (`/` for the root prims), in order.
    pub fn prim_children(&self, path: &str) -> Vec<String> {
        match self.field(path, "primChildren") {
            Some(FieldValue::TokenVector(names)) => names.clone(),
            _ => Vec::new(),
        }
    }
}

/// Why a layer could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be read.
    #[error("cannot read USD layer {}: {error}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        error: std::io::Error,
    },
    /// The file is not a layer this reader can decode.
    #[error("USD layer {}: {reason}", .path.display())]
    Malformed {
        /// The file.
        path: PathBuf,
        /// What is wrong, with the byte offset or line where that helps.
        reason: String,
    },
}

/// Which encoding a file is in, by its first bytes: crate files start with `PXR-USDC`, text ones with
/// `#usda`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    /// `#usda 1.0` text.
    Text,
    /// The binary crate format.
    Crate,
}

/// Reads and decodes the layer at `path`, text or crate by its content.
pub fn read_layer(path: &Path) -> Result<LayerData, ReadError> {
    let bytes = std::fs::read(path).map_err(|error| ReadError::Io { path: path.to_path_buf(), error })?;
    parse_layer(&bytes, path)
}

/// The encoding of `bytes`, if it is one of the two.
pub fn sniff(bytes: &[u8]) -> Option<Encoding> {
    if bytes.starts_with(super::crate_file::MAGIC) {
        Some(Encoding::Crate)
    } else if bytes.starts_with(b"#usda") {
        Some(Encoding::Text)
    } else {
        None
    }
}

/// Decodes a layer held in memory; `path` is only used in errors.
pub fn parse_layer(bytes: &[u8], path: &Path) -> Result<LayerData, ReadError> {
    let result = match sniff(bytes) {
        Some(Encoding::Crate) => super::read_crate::decode(bytes),
        Some(Encoding::Text) => super::read_text::decode(bytes),
        None => Err("neither a crate file (PXR-USDC) nor a text layer (#usda)".to_owned()),
    };
    result.map_err(|reason| ReadError::Malformed { path: path.to_path_buf(), reason })
}
