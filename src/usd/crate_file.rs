//! The crate encoding (`.usdc`, and `.usd` as crate) of a [`Layer`]: OpenUSD's binary layer format,
//! version 0.8.0 (what usd-core writes by default), written from the format's description.
//!
//! # File layout
//!
//! ```text
//! bootstrap (88 bytes)   "PXR-USDC", version bytes (0, 8, 0, 0...), offset of the table of contents,
//!                        8 reserved int64
//! value data             everything that does not fit in a field's 8-byte value representation:
//!                        arrays, dictionaries, time samples, token lists, doubles that are not floats
//! TOKENS                 token count, then the null-terminated tokens, LZ4-framed
//! STRINGS                string count, then one token index per string
//! FIELDS                 field count, the fields' token indexes (integer-coded), then their value
//!                        representations (LZ4-framed uint64)
//! FIELDSETS              field index runs, each ended by ~0 (integer-coded)
//! PATHS                  the path tree in depth-first order: path indexes, element token indexes
//!                        (negative for a property), sibling jumps (integer-coded)
//! SPECS                  one (path, field set, spec type) per spec (three integer-coded lists)
//! table of contents      section count, then name[16], start, size per section
//! ```
//!
//! All integers are little-endian. A value representation is 64 bits: bit 63 array, bit 62 inlined
//! (the payload is the value: a bool, an index into the token or string table, a float that equals the
//! double, an enum), bit 61 compressed, bits 48–55 the type, and the low 48 bits the payload (the
//! value's file offset when it is not inlined).
//!
//! # Arrays
//!
//! Arrays are a uint64 count and then the elements. `int[]` and `int64[]` arrays of 16 elements or
//! more are integer-coded ([`super::coding`]). `float[]` arrays of 16 or more are stored as coded
//! integers (`'i'`) when every element is an integer, as a lookup table and coded indexes (`'t'`) when
//! they have at most a quarter (and at most 1024) distinct values, and plainly otherwise: a uniform
//! `widths` array costs a few bytes instead of 4 per point. Unlike OpenUSD's writer, `-0.0` counts as
//! distinct from `0.0` here, so every float reads back bit for bit. Uncompressed arrays start on an
//! 8-byte boundary.

use std::collections::HashMap;

use super::coding::{compress_ints, lz4_compress};
use super::layer::{Attribute, Layer, Prim, Property, Specifier, Value};

/// The crate version this encoder writes.
pub const VERSION: [u8; 3] = [0, 8, 0];
/// The first 8 bytes of a crate file.
pub const MAGIC: &[u8; 8] = b"PXR-USDC";
/// Bytes of the bootstrap structure at the start of the file.
pub const BOOTSTRAP_BYTES: usize = 88;
/// Arrays shorter than this are never compressed.
pub const MIN_COMPRESSED_ARRAY: usize = 16;

/// Value type numbers of the format (`crateDataTypes.h`).
pub mod types {
    #![allow(missing_docs)]
    pub const BOOL: u8 = 1;
    pub const INT: u8 = 3;
    pub const UINT: u8 = 4;
    pub const INT64: u8 = 5;
    pub const HALF: u8 = 7;
    pub const FLOAT: u8 = 8;
    pub const DOUBLE: u8 = 9;
    pub const STRING: u8 = 10;
    pub const TOKEN: u8 = 11;
    pub const ASSET_PATH: u8 = 12;
    pub const VEC2D: u8 = 19;
    pub const VEC3F: u8 = 24;
    pub const DICTIONARY: u8 = 31;
    pub const TOKEN_LIST_OP: u8 = 32;
    pub const PATH_LIST_OP: u8 = 34;
    pub const PATH_VECTOR: u8 = 40;
    pub const TOKEN_VECTOR: u8 = 41;
    pub const SPECIFIER: u8 = 42;
    pub const VARIABILITY: u8 = 44;
    pub const TIME_SAMPLES: u8 = 46;
    pub const DOUBLE_VECTOR: u8 = 48;
    pub const VALUE_BLOCK: u8 = 51;
}

/// Spec types of the format (`SdfSpecType`).
pub mod spec_types {
    #![allow(missing_docs)]
    pub const ATTRIBUTE: u32 = 1;
    pub const PRIM: u32 = 6;
    pub const PSEUDO_ROOT: u32 = 7;
    pub const RELATIONSHIP: u32 = 8;
}

/// Value representation bits.
pub mod rep {
    #![allow(missing_docs)]
    pub const ARRAY: u64 = 1 << 63;
    pub const INLINED: u64 = 1 << 62;
    pub const COMPRESSED: u64 = 1 << 61;
    pub const PAYLOAD: u64 = (1 << 48) - 1;

    pub fn new(type_number: u8, flags: u64, payload: u64) -> u64 {
        flags | (u64::from(type_number) << 48) | (payload & PAYLOAD)
    }

    pub fn type_number(rep: u64) -> u8 {
        (rep >> 48) as u8
    }
}

/// `SdfListOp` header bits.
const LIST_OP_EXPLICIT: u8 = 1;
const LIST_OP_HAS_EXPLICIT_ITEMS: u8 = 2;

struct PathNode {
    element: u32,
    property: bool,
    children: Vec<u32>,
}

/// Builds one crate file in memory.
struct Encoder {
    out: Vec<u8>,
    tokens: Vec<String>,
    token_ids: HashMap<String, u32>,
    strings: Vec<u32>,
    string_ids: HashMap<String, u32>,
    fields: Vec<(u32, u64)>,
    field_ids: HashMap<(u32, u64), u32>,
    field_sets: Vec<u32>,
    field_set_ids: HashMap<Vec<u32>, u32>,
    paths: Vec<PathNode>,
    path_ids: HashMap<String, u32>,
    specs: Vec<[u32; 3]>,
}

/// Encodes `layer` as a complete crate file.
pub fn encode_layer(layer: &Layer<'_>) -> Vec<u8> {
    let mut e = Encoder {
        out: vec![0; BOOTSTRAP_BYTES],
        tokens: Vec::new(),
        token_ids: HashMap::new(),
        strings: Vec::new(),
        string_ids: HashMap::new(),
        fields: Vec::new(),
        field_ids: HashMap::new(),
        field_sets: Vec::new(),
        field_set_ids: HashMap::new(),
        paths: Vec::new(),
        path_ids: HashMap::new(),
        specs: Vec::new(),
    };
    // Token 0 is the empty token (the root's element), so no property name gets index 0, whose
    // negation could not mark it as a property.
    let root_element = e.token("");
    e.paths.push(PathNode { element: root_element, property: false, children: Vec::new() });
    e.path_ids.insert("/".to_owned(), 0);

    let mut fields = Vec::new();
    for (key, value) in &layer.metadata {
        let rep = e.pack(value);
        fields.push(e.field(key, rep));
    }
    if !layer.prims.is_empty() {
        let rep = e.token_vector(layer.prims.iter().map(|p| p.name.as_ref()));
        fields.push(e.field("primChildren", rep));
    }
    e.spec(0, spec_types::PSEUDO_ROOT, fields);
    for prim in &layer.prims {
        e.prim(prim, 0, "");
    }
    e.finish()
}

impl Encoder {
    fn token(&mut self, s: &str) -> u32 {
        if let Some(&i) = self.token_ids.get(s) {
            return i;
        }
        let i = self.tokens.len() as u32;
        self.tokens.push(s.to_owned());
        self.token_ids.insert(s.to_owned(), i);
        i
    }

    fn string(&mut self, s: &str) -> u32 {
        if let Some(&i) = self.string_ids.get(s) {
            return i;
        }
        let token = self.token(s);
        let i = self.strings.len() as u32;
        self.strings.push(token);
        self.string_ids.insert(s.to_owned(), i);
        i
    }

    fn field(&mut self, name: &str, rep: u64) -> u32 {
        let token = self.token(name);
        let next = self.fields.len() as u32;
        let index = *self.field_ids.entry((token, rep)).or_insert(next);
        if index == next {
            self.fields.push((token, rep));
        }
        index
    }

    fn spec(&mut self, path: u32, spec_type: u32, fields: Vec<u32>) {
        let next = self.field_sets.len() as u32;
        let set = match self.field_set_ids.get(&fields) {
            Some(&set) => set,
            None => {
                self.field_sets.extend_from_slice(&fields);
                self.field_sets.push(u32::MAX);
                self.field_set_ids.insert(fields, next);
                next
            }
        };
        self.specs.push([path, set, spec_type]);
    }

    /// The index of a child path of `parent` (added when new).
    fn child_path(&mut self, parent: u32, parent_text: &str, element: &str, property: bool) -> (u32, String) {
        let text = match (parent_text, property) {
            ("" | "/", false) => format!("/{element}"),
            (_, false) => format!("{parent_text}/{element}"),
            (_, true) => format!("{parent_text}.{element}"),
        };
        if let Some(&i) = self.path_ids.get(&text) {
            return (i, text);
        }
        let element = self.token(element);
        let i = self.paths.len() as u32;
        self.paths.push(PathNode { element, property, children: Vec::new() });
        self.paths[parent as usize].children.push(i);
        self.path_ids.insert(text.clone(), i);
        (i, text)
    }

    /// The index of an absolute prim path, adding it and its ancestors when new.
    fn absolute_path(&mut self, text: &str) -> u32 {
        let (mut index, mut so_far) = (0u32, String::new());
        for element in text.split('/').filter(|e| !e.is_empty()) {
            let (prim_part, property) = match element.split_once('.') {
                Some((prim, property)) => (prim, Some(property)),
                None => (element, None),
            };
            (index, so_far) = self.child_path(index, &so_far, prim_part, false);
            if let Some(property) = property {
                (index, so_far) = self.child_path(index, &so_far, property, true);
            }
        }
        index
    }

    fn prim(&mut self, prim: &Prim<'_>, parent: u32, parent_text: &str) {
        let (path, text) = self.child_path(parent, parent_text, &prim.name, false);
        let mut fields = Vec::new();
        let specifier = match prim.specifier {
            Specifier::Def => 0,
            Specifier::Over => 1,
        };
        let r = rep::new(types::SPECIFIER, rep::INLINED, specifier);
        fields.push(self.field("specifier", r));
        if let Some(type_name) = prim.type_name {
            let r = rep::new(types::TOKEN, rep::INLINED, u64::from(self.token(type_name)));
            fields.push(self.field("typeName", r));
        }
        for (key, value) in &prim.metadata {
            let r = self.pack(value);
            fields.push(self.field(key, r));
        }
        if !prim.properties.is_empty() {
            let r = self.token_vector(prim.properties.iter().map(Property::name));
            fields.push(self.field("properties", r));
        }
        if !prim.children.is_empty() {
            let r = self.token_vector(prim.children.iter().map(|c| c.name.as_ref()));
            fields.push(self.field("primChildren", r));
        }
        self.spec(path, spec_types::PRIM, fields);
        for property in &prim.properties {
            match property {
                Property::Attribute(attribute) => self.attribute(attribute, path, &text),
                Property::Relationship { name, targets } => {
                    let (property_path, _) = self.child_path(path, &text, name, true);
                    let target_ids: Vec<u32> = targets.iter().map(|t| self.absolute_path(t)).collect();
                    let offset = self.out.len() as u64;
                    self.out.push(LIST_OP_EXPLICIT | LIST_OP_HAS_EXPLICIT_ITEMS);
                    self.u64(target_ids.len() as u64);
                    for id in target_ids {
                        self.u32(id);
                    }
                    let fields = vec![
                        self.field("custom", rep::new(types::BOOL, rep::INLINED, 0)),
                        self.field("variability", rep::new(types::VARIABILITY, rep::INLINED, 1)),
                        self.field("targetPaths", rep::new(types::PATH_LIST_OP, 0, offset)),
                    ];
                    self.spec(property_path, spec_types::RELATIONSHIP, fields);
                }
            }
        }
        for child in &prim.children {
            self.prim(child, path, &text);
        }
    }

    fn attribute(&mut self, attribute: &Attribute<'_>, prim: u32, prim_text: &str) {
        let (path, _) = self.child_path(prim, prim_text, &attribute.name, true);
        let mut fields = Vec::new();
        let r = rep::new(types::TOKEN, rep::INLINED, u64::from(self.token(attribute.type_name)));
        fields.push(self.field("typeName", r));
        fields.push(self.field("custom", rep::new(types::BOOL, rep::INLINED, 0)));
        fields.push(self.field("variability", rep::new(types::VARIABILITY, rep::INLINED, u64::from(attribute.uniform))));
        for (key, value) in &attribute.metadata {
            let r = self.pack(value);
            fields.push(self.field(key, r));
        }
        if let Some(value) = &attribute.default {
            let r = self.pack(value);
            fields.push(self.field("default", r));
        }
        if !attribute.samples.is_empty() {
            let r = self.time_samples(&attribute.samples);
            fields.push(self.field("timeSamples", r));
        }
        self.spec(path, spec_types::ATTRIBUTE, fields);
    }

    fn u32(&mut self, x: u32) {
        self.out.extend_from_slice(&x.to_le_bytes());
    }

    fn u64(&mut self, x: u64) {
        self.out.extend_from_slice(&x.to_le_bytes());
    }

    fn align8(&mut self) -> u64 {
        let padded = self.out.len().next_multiple_of(8);
        self.out.resize(padded, 0);
        padded as u64
    }

    /// Reserves an int64 forward jump; returns where it is, for [`Encoder::patch_jump`].
    fn reserve_jump(&mut self) -> usize {
        let at = self.out.len();
        self.u64(0);
        at
    }

    /// Fills a reserved jump with the distance from it to the current end.
    fn patch_jump(&mut self, at: usize) {
        let distance = (self.out.len() - at) as i64;
        self.out[at..at + 8].copy_from_slice(&distance.to_le_bytes());
    }

    fn token_vector<'s>(&mut self, names: impl Iterator<Item = &'s str>) -> u64 {
        let ids: Vec<u32> = names.map(|n| self.token(n)).collect();
        let offset = self.out.len() as u64;
        self.u64(ids.len() as u64);
        for id in ids {
            self.u32(id);
        }
        rep::new(types::TOKEN_VECTOR, 0, offset)
    }

    fn time_samples(&mut self, samples: &[(f64, Value<'_>)]) -> u64 {
        let offset = self.out.len() as u64;
        let jump = self.reserve_jump();
        let times_offset = self.out.len() as u64;
        self.u64(samples.len() as u64);
        for (time, _) in samples {
            self.out.extend_from_slice(&time.to_le_bytes());
        }
        self.patch_jump(jump);
        self.u64(rep::new(types::DOUBLE_VECTOR, 0, times_offset));
        let jump = self.reserve_jump();
        let reps: Vec<u64> = samples.iter().map(|(_, value)| self.pack(value)).collect();
        self.patch_jump(jump);
        self.u64(reps.len() as u64);
        for r in reps {
            self.u64(r);
        }
        rep::new(types::TIME_SAMPLES, 0, offset)
    }

    /// Writes `value` (unless it fits in its representation) and returns its representation.
    fn pack(&mut self, value: &Value<'_>) -> u64 {
        match value {
            Value::Bool(b) => rep::new(types::BOOL, rep::INLINED, u64::from(*b)),
            Value::Double(x) => {
                let narrowed = *x as f32;
                if f64::from(narrowed).to_bits() == x.to_bits() {
                    rep::new(types::DOUBLE, rep::INLINED, u64::from(narrowed.to_bits()))
                } else {
                    let offset = self.out.len() as u64;
                    self.out.extend_from_slice(&x.to_le_bytes());
                    rep::new(types::DOUBLE, 0, offset)
                }
            }
            Value::Token(s) => rep::new(types::TOKEN, rep::INLINED, u64::from(self.token(s))),
            Value::String(s) => rep::new(types::STRING, rep::INLINED, u64::from(self.string(s))),
            Value::Asset(s) => rep::new(types::ASSET_PATH, rep::INLINED, u64::from(self.token(s))),
            Value::Floats(v) => self.float_array(v),
            Value::Vec3fs(v) => {
                if v.is_empty() {
                    return rep::new(types::VEC3F, rep::ARRAY, 0);
                }
                let offset = self.align8();
                self.u64(v.len() as u64);
                self.out.reserve(12 * v.len());
                for p in v.iter() {
                    for c in p.to_array() {
                        self.out.extend_from_slice(&c.to_le_bytes());
                    }
                }
                rep::new(types::VEC3F, rep::ARRAY, offset)
            }
            Value::Ints(v) => self.int_array(types::INT, v.len(), |_| compress_ints(v), |e| {
                for x in v.iter() {
                    e.out.extend_from_slice(&x.to_le_bytes());
                }
            }),
            Value::Int64s(v) => self.int_array(types::INT64, v.len(), |_| compress_ints(v), |e| {
                for x in v.iter() {
                    e.out.extend_from_slice(&x.to_le_bytes());
                }
            }),
            Value::Vec2ds(v) => {
                if v.is_empty() {
                    return rep::new(types::VEC2D, rep::ARRAY, 0);
                }
                let offset = self.align8();
                self.u64(v.len() as u64);
                for c in v.iter().flatten() {
                    self.out.extend_from_slice(&c.to_le_bytes());
                }
                rep::new(types::VEC2D, rep::ARRAY, offset)
            }
            Value::Assets(v) => {
                if v.is_empty() {
                    return rep::new(types::ASSET_PATH, rep::ARRAY, 0);
                }
                let ids: Vec<u32> = v.iter().map(|s| self.string(s)).collect();
                let offset = self.align8();
                self.u64(ids.len() as u64);
                for id in ids {
                    self.u32(id);
                }
                rep::new(types::ASSET_PATH, rep::ARRAY, offset)
            }
            Value::Dictionary(entries) => {
                if entries.is_empty() {
                    return rep::new(types::DICTIONARY, rep::INLINED, 0);
                }
                let mut sorted: Vec<&(std::borrow::Cow<'_, str>, Value<'_>)> = entries.iter().collect();
                sorted.sort_by(|a, b| a.0.cmp(&b.0));
                let offset = self.out.len() as u64;
                self.u64(sorted.len() as u64);
                for (key, entry) in sorted {
                    let key = self.string(key);
                    self.u32(key);
                    let jump = self.reserve_jump();
                    let r = self.pack(entry);
                    self.patch_jump(jump);
                    self.u64(r);
                }
                rep::new(types::DICTIONARY, 0, offset)
            }
        }
    }

    /// An `int[]`/`int64[]` array: integer-coded from [`MIN_COMPRESSED_ARRAY`] elements on.
    fn int_array(&mut self, type_number: u8, len: usize, compressed: impl FnOnce(&mut Self) -> Vec<u8>, plain: impl FnOnce(&mut Self)) -> u64 {
        if len == 0 {
            return rep::new(type_number, rep::ARRAY, 0);
        }
        if len < MIN_COMPRESSED_ARRAY {
            let offset = self.align8();
            self.u64(len as u64);
            plain(self);
            return rep::new(type_number, rep::ARRAY, offset);
        }
        let packed = compressed(self);
        let offset = self.out.len() as u64;
        self.u64(len as u64);
        self.u64(packed.len() as u64);
        self.out.extend_from_slice(&packed);
        rep::new(type_number, rep::ARRAY | rep::COMPRESSED, offset)
    }

    /// A `float[]` array: as integers, as a lookup table, or plain (see the module docs).
    fn float_array(&mut self, v: &[f32]) -> u64 {
        if v.is_empty() {
            return rep::new(types::FLOAT, rep::ARRAY, 0);
        }
        if v.len() >= MIN_COMPRESSED_ARRAY {
            let integral = |x: f32| (-2_147_483_648.0..2_147_483_648.0).contains(&x) && (x as i32) as f32 == x && !(x == 0.0 && x.is_sign_negative());
            if v.iter().all(|&x| integral(x)) {
                let ints: Vec<i32> = v.iter().map(|&x| x as i32).collect();
                let packed = compress_ints(&ints);
                let offset = self.out.len() as u64;
                self.u64(v.len() as u64);
                self.out.push(b'i');
                self.u64(packed.len() as u64);
                self.out.extend_from_slice(&packed);
                return rep::new(types::FLOAT, rep::ARRAY | rep::COMPRESSED, offset);
            }
            let max_table = (v.len() / 4).min(1024);
            let mut table: Vec<f32> = Vec::new();
            let mut slots: HashMap<u32, u32> = HashMap::new();
            let mut indexes: Vec<u32> = Vec::with_capacity(v.len());
            let fits = v.iter().all(|&x| {
                let next = table.len() as u32;
                let slot = *slots.entry(x.to_bits()).or_insert(next);
                if slot == next {
                    if table.len() == max_table {
                        return false;
                    }
                    table.push(x);
                }
                indexes.push(slot);
                true
            });
            if fits {
                let packed = compress_ints(&indexes);
                let offset = self.out.len() as u64;
                self.u64(v.len() as u64);
                self.out.push(b't');
                self.u32(table.len() as u32);
                for x in &table {
                    self.out.extend_from_slice(&x.to_le_bytes());
                }
                self.u64(packed.len() as u64);
                self.out.extend_from_slice(&packed);
                return rep::new(types::FLOAT, rep::ARRAY | rep::COMPRESSED, offset);
            }
        }
        let offset = self.align8();
        self.u64(v.len() as u64);
        self.out.reserve(4 * v.len());
        for x in v {
            self.out.extend_from_slice(&x.to_le_bytes());
        }
        rep::new(types::FLOAT, rep::ARRAY, offset)
    }

    /// Writes a compressed integer list as `uint64 size` + bytes.
    fn coded<I: super::coding::CodedInt>(&mut self, ints: &[I]) {
        let packed = compress_ints(ints);
        self.u64(packed.len() as u64);
        self.out.extend_from_slice(&packed);
    }

    /// Depth-first order of the path tree: (path index, element token, jump).
    fn path_order(&self) -> Vec<(u32, i32, i32)> {
        let mut order = Vec::with_capacity(self.paths.len());
        // visit(node) writes the node then its subtree; the jump of a node with both a child and a
        // sibling is its subtree's size (the sibling's distance), known once the subtree is done.
        fn visit(encoder: &Encoder, node: u32, has_sibling: bool, order: &mut Vec<(u32, i32, i32)>) {
            let n = &encoder.paths[node as usize];
            let element = if n.property { -(n.element as i32) } else { n.element as i32 };
            let at = order.len();
            order.push((node, element, 0));
            for (k, &child) in n.children.iter().enumerate() {
                visit(encoder, child, k + 1 < n.children.len(), order);
            }
            let has_child = !n.children.is_empty();
            order[at].2 = match (has_child, has_sibling) {
                (true, true) => (order.len() - at) as i32,
                (false, true) => 0,
                (true, false) => -1,
                (false, false) => -2,
            };
        }
        visit(self, 0, false, &mut order);
        order
    }

    fn finish(mut self) -> Vec<u8> {
        let mut sections: Vec<(&str, u64, u64)> = Vec::new();
        let mut section = |e: &mut Encoder, name: &'static str, write: &dyn Fn(&mut Encoder)| {
            let start = e.out.len() as u64;
            write(e);
            sections.push((name, start, e.out.len() as u64 - start));
        };
        section(&mut self, "TOKENS", &|e| {
            let mut chars = Vec::new();
            for t in &e.tokens {
                chars.extend_from_slice(t.as_bytes());
                chars.push(0);
            }
            let packed = lz4_compress(&chars);
            e.u64(e.tokens.len() as u64);
            e.u64(chars.len() as u64);
            e.u64(packed.len() as u64);
            e.out.extend_from_slice(&packed);
        });
        section(&mut self, "STRINGS", &|e| {
            e.u64(e.strings.len() as u64);
            for i in 0..e.strings.len() {
                e.u32(e.strings[i]);
            }
        });
        section(&mut self, "FIELDS", &|e| {
            e.u64(e.fields.len() as u64);
            let tokens: Vec<u32> = e.fields.iter().map(|f| f.0).collect();
            e.coded(&tokens);
            let reps: Vec<u8> = e.fields.iter().flat_map(|f| f.1.to_le_bytes()).collect();
            let packed = lz4_compress(&reps);
            e.u64(packed.len() as u64);
            e.out.extend_from_slice(&packed);
        });
        section(&mut self, "FIELDSETS", &|e| {
            e.u64(e.field_sets.len() as u64);
            let sets = e.field_sets.clone();
            e.coded(&sets);
        });
        section(&mut self, "PATHS", &|e| {
            let order = e.path_order();
            e.u64(e.paths.len() as u64);
            e.u64(order.len() as u64);
            e.coded(&order.iter().map(|o| o.0).collect::<Vec<u32>>());
            e.coded(&order.iter().map(|o| o.1).collect::<Vec<i32>>());
            e.coded(&order.iter().map(|o| o.2).collect::<Vec<i32>>());
        });
        section(&mut self, "SPECS", &|e| {
            e.u64(e.specs.len() as u64);
            for k in 0..3 {
                let column: Vec<u32> = e.specs.iter().map(|s| s[k]).collect();
                e.coded(&column);
            }
        });
        let toc = self.out.len() as u64;
        self.u64(sections.len() as u64);
        for (name, start, size) in sections {
            let mut padded = [0u8; 16];
            padded[..name.len()].copy_from_slice(name.as_bytes());
            self.out.extend_from_slice(&padded);
            self.u64(start);
            self.u64(size);
        }
        self.out[..8].copy_from_slice(MAGIC);
        self.out[8..11].copy_from_slice(&VERSION);
        self.out[16..24].copy_from_slice(&toc.to_le_bytes());
        self.out
    }
}
