//! Decoding the crate format (see [`super::crate_file`] for the layout) into [`LayerData`].
//!
//! Versions 0.4.0 to 0.14.x are read (compressed structural sections; array counts are 32-bit before
//! 0.7.0, integer arrays compressed from 0.5.0, float arrays from 0.6.0). Every offset and count is
//! checked against the file before it is used, nested values are followed at most
//! [`MAX_NESTING`] deep, and no buffer is allocated larger than the file can fill.

use std::collections::HashMap;

use super::coding::{CodedInt, decompress_ints, lz4_decompress};
use super::crate_file::{BOOTSTRAP_BYTES, MIN_COMPRESSED_ARRAY, rep, spec_types, types};
use super::read::{FieldValue, LayerData, Spec, SpecType};

/// Decoded values may take at most this many bytes per byte of file (plus [`BUDGET_SLACK`]): LZ4 and
/// the integer coding expand legitimately by up to about 255 × 32, but values shared by many
/// references (a time sample list pointing every sample at one array) must not multiply memory.
pub const BUDGET_PER_FILE_BYTE: usize = 8192;
/// Decoded bytes allowed beyond the per-byte budget.
pub const BUDGET_SLACK: usize = 1 << 20;

/// Dictionaries and time samples nest at most this deep (a file whose values point at themselves
/// would otherwise recurse without end).
pub const MAX_NESTING: usize = 16;

type Result<T> = std::result::Result<T, String>;

/// A bounds-checked position in the file.
#[derive(Clone, Copy)]
struct Cursor<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Cursor<'a> {
    fn at(bytes: &'a [u8], pos: u64) -> Result<Self> {
        let pos = usize::try_from(pos).ok().filter(|&p| p <= bytes.len()).ok_or_else(|| format!("offset {pos} is past the end of the file ({} bytes)", bytes.len()))?;
        Ok(Self { bytes, pos })
    }

    fn remaining(&self) -> usize {
        self.bytes.len() - self.pos
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        if n > self.remaining() {
            return Err(format!("{n} bytes at offset {} run past the end of the file", self.pos));
        }
        let out = &self.bytes[self.pos..self.pos + n];
        self.pos += n;
        Ok(out)
    }

    fn u8(&mut self) -> Result<u8> {
        Ok(self.take(1)?[0])
    }

    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().unwrap_or_default()))
    }

    fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap_or_default()))
    }

    fn i64(&mut self) -> Result<i64> {
        Ok(self.u64()? as i64)
    }

    /// A count of items of `item_bytes` each that must fit in the rest of the file.
    fn count(&mut self, item_bytes: usize, what: &str) -> Result<usize> {
        let at = self.pos;
        let n = self.u64()?;
        usize::try_from(n).ok().filter(|&n| n.saturating_mul(item_bytes.max(1)) <= self.remaining()).ok_or_else(|| format!("{what} count {n} at offset {at} does not fit in the file"))
    }

    /// Follows an int64 jump relative to the jump's own position.
    fn jump(&mut self) -> Result<()> {
        let start = self.pos;
        let offset = self.i64()?;
        let target = (start as i64).checked_add(offset).filter(|&t| t >= 0).ok_or_else(|| format!("bad jump {offset} at offset {start}"))?;
        *self = Cursor::at(self.bytes, target as u64)?;
        Ok(())
    }

    /// `uint64 size` then that many bytes of integer-coded, LZ4-framed integers.
    fn coded<I: CodedInt>(&mut self, count: usize) -> Result<Vec<I>> {
        let at = self.pos;
        let size = self.count(1, "compressed integers")?;
        let bytes = self.take(size)?;
        decompress_ints::<I>(bytes, count).map_err(|e| format!("compressed integers at offset {at}: {}", e.0))
    }
}

struct Decoder<'a> {
    bytes: &'a [u8],
    /// Decoded bytes still allowed.
    budget: std::cell::Cell<usize>,
    minor: u8,
    tokens: Vec<String>,
    strings: Vec<u32>,
    paths: Vec<Option<String>>,
}

/// Decodes a whole crate file.
pub fn decode(bytes: &[u8]) -> Result<LayerData> {
    if bytes.len() < BOOTSTRAP_BYTES {
        return Err(format!("{} bytes is too short for a crate file ({BOOTSTRAP_BYTES}-byte header)", bytes.len()));
    }
    let (major, minor) = (bytes[8], bytes[9]);
    if major != 0 || !(4..=14).contains(&minor) {
        return Err(format!("crate version {major}.{minor}.{} is not one this reader handles (0.4 to 0.14)", bytes[10]));
    }
    let toc_offset = u64::from_le_bytes(bytes[16..24].try_into().unwrap_or_default());
    let mut toc = Cursor::at(bytes, toc_offset).map_err(|e| format!("table of contents: {e}"))?;
    let section_count = toc.count(32, "section")?;
    let mut sections: HashMap<String, (u64, u64)> = HashMap::new();
    for _ in 0..section_count {
        let name = toc.take(16)?;
        let name = String::from_utf8_lossy(name.split(|&b| b == 0).next().unwrap_or_default()).into_owned();
        let (start, size) = (toc.u64()?, toc.u64()?);
        if start.checked_add(size).is_none_or(|end| end > bytes.len() as u64) {
            return Err(format!("section {name} ({size} bytes at {start}) runs past the end of the file"));
        }
        sections.insert(name, (start, size));
    }
    let section = |name: &str| -> Result<Cursor<'_>> {
        let (start, _) = sections.get(name).ok_or_else(|| format!("no {name} section"))?;
        Cursor::at(bytes, *start)
    };
    let budget = bytes.len().saturating_mul(BUDGET_PER_FILE_BYTE).saturating_add(BUDGET_SLACK);
    let mut d = Decoder { bytes, budget: std::cell::Cell::new(budget), minor, tokens: Vec::new(), strings: Vec::new(), paths: Vec::new() };

    let mut c = section("TOKENS")?;
    let token_count = c.count(0, "token")?;
    let chars_len = c.u64()?;
    let packed = c.count(1, "token bytes")?;
    let chars = lz4_decompress(c.take(packed)?, usize::try_from(chars_len).unwrap_or(usize::MAX)).map_err(|e| format!("tokens: {}", e.0))?;
    if chars.len() as u64 != chars_len || chars.last().is_some_and(|&b| b != 0) {
        return Err("the tokens section does not decompress to its stated size of null-terminated strings".into());
    }
    d.tokens = chars.split(|&b| b == 0).take(token_count).map(|t| String::from_utf8_lossy(t).into_owned()).collect();
    if d.tokens.len() != token_count {
        return Err(format!("the tokens section claims {token_count} tokens and holds {}", d.tokens.len()));
    }

    let mut c = section("STRINGS")?;
    let string_count = c.count(4, "string")?;
    for _ in 0..string_count {
        let token = c.u32()?;
        d.token(token)?;
        d.strings.push(token);
    }

    let mut c = section("FIELDS")?;
    let field_count = c.count(0, "field")?;
    let field_tokens = c.coded::<u32>(field_count)?;
    let reps_size = c.count(1, "field value")?;
    let reps = lz4_decompress(c.take(reps_size)?, field_count.saturating_mul(8)).map_err(|e| format!("field values: {}", e.0))?;
    if reps.len() != field_count * 8 {
        return Err(format!("{field_count} fields but {} bytes of value representations", reps.len()));
    }
    let field_reps: Vec<u64> = reps.chunks_exact(8).map(|b| u64::from_le_bytes(b.try_into().unwrap_or_default())).collect();

    let mut c = section("FIELDSETS")?;
    let set_count = c.count(0, "field set entry")?;
    let field_sets = c.coded::<u32>(set_count)?;

    let mut c = section("PATHS")?;
    let path_count = c.count(0, "path")?;
    let encoded_count = c.count(0, "encoded path")?;
    if path_count > encoded_count.saturating_add(1) {
        return Err(format!("{path_count} paths but only {encoded_count} encoded"));
    }
    let path_indexes = c.coded::<u32>(encoded_count)?;
    let elements = c.coded::<i32>(encoded_count)?;
    let jumps = c.coded::<i32>(encoded_count)?;
    d.paths = vec![None; path_count];
    d.build_paths(&path_indexes, &elements, &jumps)?;

    let mut c = section("SPECS")?;
    let spec_count = c.count(0, "spec")?;
    let spec_paths = c.coded::<u32>(spec_count)?;
    let spec_sets = c.coded::<u32>(spec_count)?;
    let spec_kinds = c.coded::<u32>(spec_count)?;

    let mut layer = LayerData::default();
    for i in 0..spec_count {
        let path = d.paths.get(spec_paths[i] as usize).cloned().flatten().ok_or_else(|| format!("spec {i} names path {} which is not in the file", spec_paths[i]))?;
        let spec_type = match spec_kinds[i] {
            spec_types::ATTRIBUTE => SpecType::Attribute,
            spec_types::PRIM => SpecType::Prim,
            spec_types::PSEUDO_ROOT => SpecType::PseudoRoot,
            spec_types::RELATIONSHIP => SpecType::Relationship,
            other => SpecType::Other(other),
        };
        let mut fields = Vec::new();
        let start = spec_sets[i] as usize;
        let run = field_sets.get(start..).ok_or_else(|| format!("spec {path}: field set {start} is past the field sets"))?;
        let mut terminated = false;
        for &field in run {
            if field == u32::MAX {
                terminated = true;
                break;
            }
            let field = field as usize;
            let (&token, &value_rep) = field_tokens.get(field).zip(field_reps.get(field)).ok_or_else(|| format!("spec {path}: field {field} is not in the file"))?;
            let name = d.token(token)?.to_owned();
            let value = d.value(value_rep, 0).map_err(|e| format!("{path} field {name}: {e}"))?;
            fields.push((name, value));
        }
        if !terminated {
            return Err(format!("spec {path}: its field set is not terminated"));
        }
        if layer.specs.insert(path.clone(), Spec { spec_type, fields }).is_some() {
            return Err(format!("spec {path} appears twice"));
        }
    }
    Ok(layer)
}

impl Decoder<'_> {
    /// Charges `count` items of `item_bytes` to the decoding budget.
    fn charge(&self, count: usize, item_bytes: usize) -> Result<()> {
        let cost = count.saturating_mul(item_bytes.max(1));
        let left = self.budget.get().checked_sub(cost).ok_or_else(|| format!("decoded values would exceed {BUDGET_PER_FILE_BYTE} bytes per byte of file"))?;
        self.budget.set(left);
        Ok(())
    }

    fn token(&self, index: u32) -> Result<&str> {
        self.tokens.get(index as usize).map(String::as_str).ok_or_else(|| format!("token index {index} is not in the token table ({} tokens)", self.tokens.len()))
    }

    fn string(&self, index: u32) -> Result<&str> {
        let token = *self.strings.get(index as usize).ok_or_else(|| format!("string index {index} is not in the string table"))?;
        self.token(token)
    }

    fn path(&self, index: u32) -> Result<String> {
        self.paths.get(index as usize).cloned().flatten().ok_or_else(|| format!("path index {index} is not in the path table"))
    }

    /// Rebuilds path texts from the depth-first encoding; each encoded entry is visited once.
    fn build_paths(&mut self, indexes: &[u32], elements: &[i32], jumps: &[i32]) -> Result<()> {
        let mut visited = vec![false; indexes.len()];
        // (next entry, parent path text or None for the root)
        let mut work: Vec<(usize, Option<String>)> = if indexes.is_empty() { Vec::new() } else { vec![(0, None)] };
        while let Some((mut current, mut parent)) = work.pop() {
            loop {
                let this = current;
                if this >= indexes.len() || std::mem::replace(&mut visited[this], true) {
                    return Err(format!("corrupt path tree at entry {this}"));
                }
                current += 1;
                let text = match &parent {
                    None => "/".to_owned(),
                    Some(parent) => {
                        let element = self.token(elements[this].unsigned_abs())?;
                        if elements[this] < 0 {
                            format!("{parent}.{element}")
                        } else if parent == "/" {
                            format!("/{element}")
                        } else {
                            format!("{parent}/{element}")
                        }
                    }
                };
                let slot = self.paths.get_mut(indexes[this] as usize).ok_or_else(|| format!("path index {} is past the path table", indexes[this]))?;
                *slot = Some(text.clone());
                let jump = jumps[this];
                let (has_child, has_sibling) = (jump > 0 || jump == -1, jump >= 0);
                if has_child {
                    if has_sibling {
                        work.push((this + jump as usize, parent.clone()));
                    }
                    parent = Some(text);
                } else if !has_sibling {
                    break;
                }
            }
        }
        Ok(())
    }

    /// An array's element count, which must fit in the rest of the file at `item_bytes` each; 0 for a
    /// compressed array, whose elements take at least two bits of integer coding each before LZ4's
    /// at most 255-fold expansion.
    fn array_count(&self, c: &mut Cursor<'_>, item_bytes: usize) -> Result<usize> {
        let at = c.pos;
        let n = if self.minor < 7 { u64::from(c.u32()?) } else { c.u64()? };
        let room = c.remaining().checked_div(item_bytes).unwrap_or_else(|| c.remaining().saturating_mul(4 * 255).saturating_add(16));
        usize::try_from(n).ok().filter(|&n| n <= room).ok_or_else(|| format!("array count {n} at offset {at} does not fit in the file"))
    }

    fn plain<T, const N: usize>(&self, c: &mut Cursor<'_>, count: usize, convert: impl Fn([u8; N]) -> T) -> Result<Vec<T>> {
        self.charge(count, N)?;
        let bytes = c.take(count.checked_mul(N).ok_or("array size overflows")?)?;
        Ok(bytes.chunks_exact(N).map(|b| convert(b.try_into().unwrap_or([0; N]))).collect())
    }

    fn ints<I: CodedInt, const N: usize>(&self, c: &mut Cursor<'_>, compressed: bool, convert: impl Fn([u8; N]) -> I) -> Result<Vec<I>> {
        if compressed && self.minor >= 5 {
            // A compressed array stores its elements in at least two bits each.
            let count = self.array_count(c, 0)?;
            if count < MIN_COMPRESSED_ARRAY {
                return self.plain(c, count, convert);
            }
            self.charge(count, I::BYTES)?;
            c.coded::<I>(count)
        } else {
            let count = self.array_count(c, N)?;
            self.plain(c, count, convert)
        }
    }

    fn floats(&self, c: &mut Cursor<'_>, compressed: bool) -> Result<Vec<f32>> {
        if !(compressed && self.minor >= 6) {
            let count = self.array_count(c, 4)?;
            return self.plain(c, count, f32::from_le_bytes);
        }
        let count = self.array_count(c, 0)?;
        if count < MIN_COMPRESSED_ARRAY {
            return self.plain(c, count, f32::from_le_bytes);
        }
        self.charge(count, 8)?;
        match c.u8()? {
            b'i' => Ok(c.coded::<i32>(count)?.into_iter().map(|i| i as f32).collect()),
            b't' => {
                let table_len = c.u32()? as usize;
                let table: Vec<f32> = self.plain(c, table_len, f32::from_le_bytes)?;
                let indexes = c.coded::<u32>(count)?;
                indexes.into_iter().map(|i| table.get(i as usize).copied().ok_or_else(|| format!("lookup index {i} past a table of {table_len}"))).collect()
            }
            code => Err(format!("unknown float array code {code}")),
        }
    }

    /// Decodes one value representation.
    fn value(&self, value_rep: u64, depth: usize) -> Result<FieldValue> {
        if depth > MAX_NESTING {
            return Err(format!("values nest more than {MAX_NESTING} deep"));
        }
        let payload = value_rep & rep::PAYLOAD;
        let type_number = rep::type_number(value_rep);
        let (array, inlined, compressed) = (value_rep & rep::ARRAY != 0, value_rep & rep::INLINED != 0, value_rep & rep::COMPRESSED != 0);
        let low = payload as u32;
        if array {
            if payload == 0 {
                return Ok(match type_number {
                    types::FLOAT => FieldValue::Floats(Vec::new()),
                    types::DOUBLE => FieldValue::Doubles(Vec::new()),
                    types::INT => FieldValue::Ints(Vec::new()),
                    types::INT64 => FieldValue::Int64s(Vec::new()),
                    types::VEC3F => FieldValue::Vec3fs(Vec::new()),
                    types::VEC2D => FieldValue::Vec2ds(Vec::new()),
                    types::ASSET_PATH => FieldValue::Assets(Vec::new()),
                    types::TOKEN => FieldValue::Tokens(Vec::new()),
                    other => FieldValue::Unsupported(format!("array of type {other}")),
                });
            }
            let mut c = Cursor::at(self.bytes, payload)?;
            if self.minor < 5 {
                c.u32()?;
            }
            return Ok(match type_number {
                types::FLOAT => FieldValue::Floats(self.floats(&mut c, compressed)?),
                types::INT => FieldValue::Ints(self.ints(&mut c, compressed, i32::from_le_bytes)?),
                types::INT64 => FieldValue::Int64s(self.ints(&mut c, compressed, i64::from_le_bytes)?),
                types::DOUBLE if !compressed => {
                    let n = self.array_count(&mut c, 8)?;
                    FieldValue::Doubles(self.plain(&mut c, n, f64::from_le_bytes)?)
                }
                types::VEC3F => {
                    let n = self.array_count(&mut c, 12)?;
                    FieldValue::Vec3fs(self.plain(&mut c, n, |b: [u8; 12]| {
                        let f = |k: usize| f32::from_le_bytes([b[k], b[k + 1], b[k + 2], b[k + 3]]);
                        [f(0), f(4), f(8)]
                    })?)
                }
                types::VEC2D => {
                    let n = self.array_count(&mut c, 16)?;
                    FieldValue::Vec2ds(self.plain(&mut c, n, |b: [u8; 16]| {
                        let f = |k: usize| f64::from_le_bytes(b[k..k + 8].try_into().unwrap_or_default());
                        [f(0), f(8)]
                    })?)
                }
                types::ASSET_PATH | types::TOKEN => {
                    let n = self.array_count(&mut c, 4)?;
                    self.charge(n, 32)?;
                    let ids: Vec<u32> = self.plain(&mut c, n, u32::from_le_bytes)?;
                    if type_number == types::ASSET_PATH {
                        FieldValue::Assets(ids.into_iter().map(|i| self.string(i).map(str::to_owned)).collect::<Result<_>>()?)
                    } else {
                        FieldValue::Tokens(ids.into_iter().map(|i| self.token(i).map(str::to_owned)).collect::<Result<_>>()?)
                    }
                }
                other => FieldValue::Unsupported(format!("array of type {other}")),
            });
        }
        match type_number {
            types::BOOL => return Ok(FieldValue::Bool(low != 0)),
            types::TOKEN => return Ok(FieldValue::Token(self.token(low)?.to_owned())),
            types::STRING => return Ok(FieldValue::String(self.string(low)?.to_owned())),
            types::ASSET_PATH => return Ok(FieldValue::Asset(self.token(low)?.to_owned())),
            types::SPECIFIER => return Ok(FieldValue::Specifier(low)),
            types::VARIABILITY => return Ok(FieldValue::Variability(low)),
            types::VALUE_BLOCK => return Ok(FieldValue::Unsupported("value block".into())),
            _ => {}
        }
        if inlined {
            return Ok(match type_number {
                types::DOUBLE | types::FLOAT => FieldValue::Double(f64::from(f32::from_bits(low))),
                types::INT => FieldValue::Int(i64::from(low as i32)),
                types::UINT => FieldValue::Int(i64::from(low)),
                types::INT64 => FieldValue::Int(i64::from(low as i32)),
                types::DICTIONARY => FieldValue::Dictionary(Vec::new()),
                other => FieldValue::Unsupported(format!("inlined value of type {other}")),
            });
        }
        let mut c = Cursor::at(self.bytes, payload)?;
        Ok(match type_number {
            types::DOUBLE => FieldValue::Double(f64::from_bits(c.u64()?)),
            types::INT64 => FieldValue::Int(c.i64()?),
            types::TOKEN_VECTOR => {
                let n = c.count(4, "token list")?;
                self.charge(n, 32)?;
                FieldValue::TokenVector((0..n).map(|_| c.u32().and_then(|i| self.token(i).map(str::to_owned))).collect::<Result<_>>()?)
            }
            types::DOUBLE_VECTOR => {
                let n = c.count(8, "double list")?;
                FieldValue::Doubles(self.plain(&mut c, n, f64::from_le_bytes)?)
            }
            types::PATH_VECTOR => {
                let n = c.count(4, "path list")?;
                self.charge(n, 32)?;
                FieldValue::Paths((0..n).map(|_| c.u32().and_then(|i| self.path(i))).collect::<Result<_>>()?)
            }
            types::PATH_LIST_OP => {
                let header = c.u8()?;
                let mut listed = Vec::new();
                // Explicit, added, deleted, ordered, prepended, appended: in the writer's order
                // (explicit, added, prepended, appended, deleted, ordered).
                for bit in [1u8, 2, 5, 6, 3, 4] {
                    if header & (1 << bit) != 0 {
                        let n = c.count(4, "list op item")?;
                        self.charge(n, 32)?;
                        let items: Vec<String> = (0..n).map(|_| c.u32().and_then(|i| self.path(i))).collect::<Result<_>>()?;
                        if bit != 3 && bit != 4 {
                            listed.extend(items);
                        }
                    }
                }
                FieldValue::Paths(listed)
            }
            types::DICTIONARY => {
                let n = c.count(12, "dictionary entry")?;
                self.charge(n, 64)?;
                let mut entries = Vec::with_capacity(n);
                for _ in 0..n {
                    let key = self.string(c.u32()?)?.to_owned();
                    let mut at = c;
                    at.jump()?;
                    let entry_rep = at.u64()?;
                    entries.push((key, self.value(entry_rep, depth + 1)?));
                    c = at;
                }
                FieldValue::Dictionary(entries)
            }
            types::TIME_SAMPLES => {
                c.jump()?;
                let times = match self.value(c.u64()?, depth + 1)? {
                    FieldValue::Doubles(times) => times,
                    other => return Err(format!("time sample times are {other:?}, not doubles")),
                };
                c.jump()?;
                let n = c.count(8, "time sample")?;
                self.charge(n, 64)?;
                if n != times.len() {
                    return Err(format!("{} sample times but {n} values", times.len()));
                }
                let mut samples = Vec::with_capacity(n);
                for time in times {
                    samples.push((time, self.value(c.u64()?, depth + 1)?));
                }
                FieldValue::TimeSamples(samples)
            }
            other => FieldValue::Unsupported(format!("value of type {other}")),
        })
    }
}
