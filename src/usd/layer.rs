//! What a layer holds, independent of its encoding: the description that the text ([`super::text`])
//! and crate ([`super::crate_file`]) encoders both write. Arrays are borrowed where the caller has
//! them, so a frame of a million points is not copied to be described.

use std::borrow::Cow;

use glam::Vec3;

/// A value of a field, an attribute default or a time sample.
#[derive(Debug, Clone, PartialEq)]
pub enum Value<'a> {
    /// `bool`.
    Bool(bool),
    /// `double`.
    Double(f64),
    /// `token`.
    Token(Cow<'a, str>),
    /// `string`.
    String(Cow<'a, str>),
    /// `asset` (written `@path@`).
    Asset(Cow<'a, str>),
    /// `float[]`.
    Floats(Cow<'a, [f32]>),
    /// `float3[]`, `point3f[]`, `vector3f[]`: the role is the attribute's type name.
    Vec3fs(Cow<'a, [Vec3]>),
    /// `int[]`.
    Ints(Cow<'a, [i32]>),
    /// `int64[]`.
    Int64s(Cow<'a, [i64]>),
    /// `double2[]`.
    Vec2ds(Vec<[f64; 2]>),
    /// `asset[]`.
    Assets(Vec<String>),
    /// `dictionary`, entries in the order given.
    Dictionary(Vec<(Cow<'a, str>, Value<'a>)>),
}

impl Value<'_> {
    /// The text format's type name of the value, as it appears in a dictionary.
    pub fn type_name(&self) -> &'static str {
        match self {
            Value::Bool(_) => "bool",
            Value::Double(_) => "double",
            Value::Token(_) => "token",
            Value::String(_) => "string",
            Value::Asset(_) => "asset",
            Value::Floats(_) => "float[]",
            Value::Vec3fs(_) => "float3[]",
            Value::Ints(_) => "int[]",
            Value::Int64s(_) => "int64[]",
            Value::Vec2ds(_) => "double2[]",
            Value::Assets(_) => "asset[]",
            Value::Dictionary(_) => "dictionary",
        }
    }
}

/// `def` (the prim is defined here) or `over` (opinions about a prim defined elsewhere).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Specifier {
    /// `def`.
    Def,
    /// `over`.
    Over,
}

/// An attribute: its declaration, metadata, and optionally a default and time samples.
#[derive(Debug, Clone, PartialEq)]
pub struct Attribute<'a> {
    /// Property name (`points`, `primvars:temperature`).
    pub name: Cow<'a, str>,
    /// Value type name (`point3f[]`, `token`).
    pub type_name: &'static str,
    /// `uniform` rather than varying.
    pub uniform: bool,
    /// Attribute metadata (`interpolation`).
    pub metadata: Vec<(&'static str, Value<'a>)>,
    /// The default value.
    pub default: Option<Value<'a>>,
    /// Time samples, in increasing time.
    pub samples: Vec<(f64, Value<'a>)>,
}

impl<'a> Attribute<'a> {
    /// A varying attribute with no value, metadata or samples.
    pub fn declare(name: impl Into<Cow<'a, str>>, type_name: &'static str) -> Self {
        Self { name: name.into(), type_name, uniform: false, metadata: Vec::new(), default: None, samples: Vec::new() }
    }

    /// With `metadata` added.
    pub fn with_metadata(mut self, key: &'static str, value: Value<'a>) -> Self {
        self.metadata.push((key, value));
        self
    }

    /// With a default value.
    pub fn with_default(mut self, value: Value<'a>) -> Self {
        self.default = Some(value);
        self
    }

    /// With one time sample added.
    pub fn with_sample(mut self, time: f64, value: Value<'a>) -> Self {
        self.samples.push((time, value));
        self
    }
}

/// A property of a prim.
#[derive(Debug, Clone, PartialEq)]
pub enum Property<'a> {
    /// An attribute.
    Attribute(Attribute<'a>),
    /// A relationship with explicit target paths.
    Relationship {
        /// Property name.
        name: Cow<'a, str>,
        /// Absolute prim paths.
        targets: Vec<String>,
    },
}

impl Property<'_> {
    /// The property's name.
    pub fn name(&self) -> &str {
        match self {
            Property::Attribute(a) => &a.name,
            Property::Relationship { name, .. } => name,
        }
    }
}

/// A prim and everything below it.
#[derive(Debug, Clone, PartialEq)]
pub struct Prim<'a> {
    /// `def` or `over`.
    pub specifier: Specifier,
    /// Schema type name (`Xform`, `Points`), if any.
    pub type_name: Option<&'static str>,
    /// Prim name, a valid identifier.
    pub name: Cow<'a, str>,
    /// Prim metadata (`clips`, `customData`).
    pub metadata: Vec<(&'static str, Value<'a>)>,
    /// Properties, in order.
    pub properties: Vec<Property<'a>>,
    /// Child prims, in order.
    pub children: Vec<Prim<'a>>,
}

impl<'a> Prim<'a> {
    /// A `def` of type `type_name`, empty.
    pub fn def(type_name: &'static str, name: impl Into<Cow<'a, str>>) -> Self {
        Self { specifier: Specifier::Def, type_name: Some(type_name), name: name.into(), metadata: Vec::new(), properties: Vec::new(), children: Vec::new() }
    }

    /// An `over` without a type, empty.
    pub fn over(name: impl Into<Cow<'a, str>>) -> Self {
        Self { specifier: Specifier::Over, type_name: None, name: name.into(), metadata: Vec::new(), properties: Vec::new(), children: Vec::new() }
    }
}

/// A whole layer: its metadata (`defaultPrim`, `documentation`, `upAxis`, time codes...) and its root
/// prims.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Layer<'a> {
    /// Layer metadata, in order. `documentation` is written `doc` in text.
    pub metadata: Vec<(&'static str, Value<'a>)>,
    /// Root prims.
    pub prims: Vec<Prim<'a>>,
}
