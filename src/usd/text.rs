//! The text encoding (`.usda`) of a [`Layer`].
//!
//! # Numbers
//!
//! Floats are written with Rust's shortest round-trip formatting (`{}`, or `{:e}` for magnitudes below
//! 1e-5 or from 1e15 up, which keeps strings short and keeps the usda parser from reading a huge integer
//! literal). usd-core parses a number to `double` (correctly rounded) and then casts it to `float`; that
//! double rounding gives back the wrong neighbour for exactly one f32 magnitude's shortest text
//! (±7.038531e-26), which `write_f32` detects and writes with more digits. The unit test
//! `f32_text_round_trips_through_f64` checks the round trip on sampled values; the `#[ignore]`d test next
//! to it sweeps all 2³² patterns (about 9 minutes on 2 cores in release). Doubles are written with their
//! own shortest round-trip text. Callers never pass non-finite values (the writers refuse them first).

use std::fmt::Write as _;
use std::io::{self, Write};

use glam::Vec3;

use super::layer::{Attribute, Layer, Prim, Property, Specifier, Value};

/// Writes `layer` as a `#usda 1.0` text layer.
pub fn write_layer(w: &mut impl Write, layer: &Layer<'_>) -> io::Result<()> {
    w.write_all(b"#usda 1.0\n")?;
    if !layer.metadata.is_empty() {
        w.write_all(b"(\n")?;
        for (key, value) in &layer.metadata {
            let key = if *key == "documentation" { "doc" } else { key };
            write!(w, "    {key} = ")?;
            write_value(w, value, 1)?;
            w.write_all(b"\n")?;
        }
        w.write_all(b")\n")?;
    }
    for prim in &layer.prims {
        w.write_all(b"\n")?;
        write_prim(w, prim, 0)?;
    }
    Ok(())
}

fn indent(w: &mut impl Write, depth: usize) -> io::Result<()> {
    for _ in 0..depth {
        w.write_all(b"    ")?;
    }
    Ok(())
}

fn write_prim(w: &mut impl Write, prim: &Prim<'_>, depth: usize) -> io::Result<()> {
    indent(w, depth)?;
    w.write_all(match prim.specifier {
        Specifier::Def => b"def ",
        Specifier::Over => b"over ",
    })?;
    if let Some(type_name) = prim.type_name {
        write!(w, "{type_name} ")?;
    }
    write!(w, "\"{}\"", escape_string(&prim.name))?;
    write_metadata_block(w, &prim.metadata, depth)?;
    w.write_all(b"\n")?;
    indent(w, depth)?;
    w.write_all(b"{\n")?;
    for property in &prim.properties {
        match property {
            Property::Attribute(attribute) => write_attribute(w, attribute, depth + 1)?,
            Property::Relationship { name, targets } => {
                indent(w, depth + 1)?;
                write!(w, "rel {name}")?;
                match targets.as_slice() {
                    [] => {}
                    [one] => write!(w, " = <{one}>")?,
                    many => {
                        w.write_all(b" = [")?;
                        for (i, t) in many.iter().enumerate() {
                            write!(w, "{}<{t}>", if i > 0 { ", " } else { "" })?;
                        }
                        w.write_all(b"]")?;
                    }
                }
                w.write_all(b"\n")?;
            }
        }
    }
    for (i, child) in prim.children.iter().enumerate() {
        if i > 0 || !prim.properties.is_empty() {
            w.write_all(b"\n")?;
        }
        write_prim(w, child, depth + 1)?;
    }
    indent(w, depth)?;
    w.write_all(b"}\n")
}

/// ` (\n    key = value\n)` after a prim or attribute header, nothing when there is no metadata.
fn write_metadata_block(w: &mut impl Write, metadata: &[(&'static str, Value<'_>)], depth: usize) -> io::Result<()> {
    if metadata.is_empty() {
        return Ok(());
    }
    w.write_all(b" (\n")?;
    for (key, value) in metadata {
        indent(w, depth + 1)?;
        write!(w, "{key} = ")?;
        write_value(w, value, depth + 1)?;
        w.write_all(b"\n")?;
    }
    indent(w, depth)?;
    w.write_all(b")")
}

fn write_attribute(w: &mut impl Write, attribute: &Attribute<'_>, depth: usize) -> io::Result<()> {
    let uniform = if attribute.uniform { "uniform " } else { "" };
    let (type_name, name) = (attribute.type_name, &attribute.name);
    if attribute.samples.is_empty() || attribute.default.is_some() || !attribute.metadata.is_empty() {
        indent(w, depth)?;
        write!(w, "{uniform}{type_name} {name}")?;
        if let Some(value) = &attribute.default {
            w.write_all(b" = ")?;
            write_value(w, value, depth)?;
        }
        write_metadata_block(w, &attribute.metadata, depth)?;
        w.write_all(b"\n")?;
    }
    if !attribute.samples.is_empty() {
        indent(w, depth)?;
        writeln!(w, "{uniform}{type_name} {name}.timeSamples = {{")?;
        for (time, value) in &attribute.samples {
            indent(w, depth + 1)?;
            write_f64(w, *time)?;
            w.write_all(b": ")?;
            write_value(w, value, depth + 1)?;
            w.write_all(b",\n")?;
        }
        indent(w, depth)?;
        w.write_all(b"}\n")?;
    }
    Ok(())
}

fn write_value(w: &mut impl Write, value: &Value<'_>, depth: usize) -> io::Result<()> {
    match value {
        Value::Bool(b) => write!(w, "{}", if *b { "true" } else { "false" }),
        Value::Double(x) => write_f64(w, *x),
        Value::Token(s) | Value::String(s) => write!(w, "\"{}\"", escape_string(s)),
        Value::Asset(s) => write!(w, "@{}@", escape_asset(s)),
        Value::Floats(v) => write_list(w, v, |w, &x| write_f32(w, x)),
        Value::Vec3fs(v) => write_vec3s(w, v),
        Value::Ints(v) => write_list(w, v, |w, x| write!(w, "{x}")),
        Value::Int64s(v) => write_list(w, v, |w, x| write!(w, "{x}")),
        Value::Vec2ds(v) => write_list(w, v, |w, [a, b]| {
            w.write_all(b"(")?;
            write_f64(w, *a)?;
            w.write_all(b", ")?;
            write_f64(w, *b)?;
            w.write_all(b")")
        }),
        Value::Assets(v) => write_list(w, v, |w, s| write!(w, "@{}@", escape_asset(s))),
        Value::Dictionary(entries) => {
            w.write_all(b"{\n")?;
            for (key, entry) in entries {
                indent(w, depth + 1)?;
                write!(w, "{} {key} = ", entry.type_name())?;
                write_value(w, entry, depth + 1)?;
                w.write_all(b"\n")?;
            }
            indent(w, depth)?;
            w.write_all(b"}")
        }
    }
}

fn write_list<W: Write, T>(w: &mut W, items: &[T], mut item: impl FnMut(&mut W, &T) -> io::Result<()>) -> io::Result<()> {
    w.write_all(b"[")?;
    for (i, x) in items.iter().enumerate() {
        if i > 0 {
            w.write_all(b", ")?;
        }
        item(w, x)?;
    }
    w.write_all(b"]")
}

fn write_vec3s(w: &mut impl Write, v: &[Vec3]) -> io::Result<()> {
    write_list(w, v, |w, p| {
        w.write_all(b"(")?;
        write_f32(w, p.x)?;
        w.write_all(b", ")?;
        write_f32(w, p.y)?;
        w.write_all(b", ")?;
        write_f32(w, p.z)?;
        w.write_all(b")")
    })
}

/// Shortest text that reads back as the same f32 in usd-core, which parses to f64 and then casts to f32
/// (see the module docs).
///
/// That double rounding breaks Rust's shortest f32 text for exactly one magnitude among all 2³² patterns
/// (±7.038531e-26, bits `0x15ae43fd`: the text lies so close to the midpoint between two f32s that its
/// nearest f64 rounds the other way); it lies in the `{:e}` branch, so only that branch is checked, and a
/// failure is written as the shortest f64 text of the exact value, which always reads back exactly.
pub(crate) fn write_f32(w: &mut impl Write, x: f32) -> io::Result<()> {
    debug_assert!(x.is_finite());
    let a = x.abs();
    if a != 0.0 && !(1e-5..1e15).contains(&a) {
        let mut buf = StackText::new();
        let _ = write!(buf, "{x:e}");
        let text = buf.as_str();
        if text.parse::<f64>().is_ok_and(|d| d as f32 == x) { w.write_all(text.as_bytes()) } else { write!(w, "{:e}", f64::from(x)) }
    } else {
        write!(w, "{x}")
    }
}

/// Shortest round-trip text of a double, in exponent form outside [1e-5, 1e15).
pub(crate) fn write_f64(w: &mut impl Write, x: f64) -> io::Result<()> {
    let a = x.abs();
    if a != 0.0 && !(1e-5..1e15).contains(&a) { write!(w, "{x:e}") } else { write!(w, "{x}") }
}

/// A fixed buffer for one number's text (the longest `{:e}` of an f32 is 15 bytes).
struct StackText {
    buf: [u8; 32],
    len: usize,
}

impl StackText {
    fn new() -> Self {
        Self { buf: [0; 32], len: 0 }
    }

    fn as_str(&self) -> &str {
        std::str::from_utf8(&self.buf[..self.len]).unwrap_or("")
    }
}

impl std::fmt::Write for StackText {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        let end = self.len + s.len();
        let slot = self.buf.get_mut(self.len..end).ok_or(std::fmt::Error)?;
        slot.copy_from_slice(s.as_bytes());
        self.len = end;
        Ok(())
    }
}

/// [`write_f32`] into a string.
#[cfg(test)]
fn format_f32(x: f32) -> String {
    let mut buf = Vec::with_capacity(16);
    // Writing into a Vec cannot fail.
    let _ = write_f32(&mut buf, x);
    String::from_utf8(buf).unwrap_or_default()
}

/// Escapes a string for a double-quoted usda string literal.
pub(crate) fn escape_string(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if c.is_control() => {
                let mut buf = [0u8; 4];
                for b in c.encode_utf8(&mut buf).bytes() {
                    let _ = write!(out, "\\x{b:02x}");
                }
            }
            c => out.push(c),
        }
    }
    out
}

/// Asset paths are `@...@`; the writers only pass names without `@` (they check), so this only guards
/// against a future caller.
pub(crate) fn escape_asset(s: &str) -> String {
    s.replace('@', "_")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn float_text_forms() {
        assert_eq!(format_f32(0.01), "0.01");
        assert_eq!(format_f32(1.0), "1");
        assert_eq!(format_f32(-0.0), "-0");
        assert_eq!(format_f32(0.1 + 0.2), "0.3");
        assert_eq!(format_f32(1.0e-7), "1e-7");
        assert_eq!(format_f32(f32::MAX), "3.4028235e38");
        assert_eq!(format_f32(f32::from_bits(1)), "1e-45");
        assert_eq!(format_f32(123456.79), "123456.79");
        assert_eq!(escape_string("a\"b\\c\nd\u{1}é"), "a\\\"b\\\\c\\nd\\x01é");
        let mut buf = Vec::new();
        write_f64(&mut buf, 1e300).unwrap();
        write_f64(&mut buf, 24.0).unwrap();
        assert_eq!(String::from_utf8(buf).unwrap(), "1e30024");
    }

    fn round_trips(bits: u32) -> bool {
        let x = f32::from_bits(bits);
        if !x.is_finite() {
            return true;
        }
        // usd-core: text -> double (correctly rounded) -> static_cast<float>.
        let back = format_f32(x).parse::<f64>().unwrap() as f32;
        back.to_bits() == bits
    }

    #[test]
    fn f32_text_round_trips_through_f64() {
        // Every 65537th bit pattern (all exponents, both signs) plus the neighbourhoods of 0, 1 and the
        // extremes.
        let mut bits = 0u32;
        loop {
            assert!(round_trips(bits), "{:e} ({bits:#x})", f32::from_bits(bits));
            match bits.checked_add(65_537) {
                Some(b) => bits = b,
                None => break,
            }
        }
        // The one value whose shortest f32 text double-rounds to its neighbour through f64.
        assert_eq!(f32::from_bits(0x15ae43fd).to_string(), "0.00000000000000000000000007038531");
        assert_eq!(format_f32(f32::from_bits(0x15ae43fd)), "7.038530691851209e-26");
        assert!(round_trips(0x15ae43fd) && round_trips(0x95ae43fd));
        for centre in [0.0f32, 1.0, 0.01, f32::MAX, f32::MIN_POSITIVE, f32::from_bits(0x15ae43fd)] {
            let c = centre.to_bits();
            for b in c.saturating_sub(5000)..=c.saturating_add(5000) {
                assert!(round_trips(b) && round_trips(b | 0x8000_0000), "{b:#x}");
            }
        }
    }

    /// All 2³² bit patterns; takes minutes in release (`cargo test --release -- --ignored`).
    #[test]
    #[ignore]
    fn f32_text_round_trips_through_f64_exhaustive() {
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get()) as u64;
        let chunk = (1u64 << 32).div_ceil(threads);
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                std::thread::spawn(move || {
                    let end = ((t + 1) * chunk).min(1 << 32);
                    (t * chunk..end).filter(|&b| !round_trips(b as u32)).count()
                })
            })
            .collect();
        let failures: usize = handles.into_iter().map(|h| h.join().unwrap()).sum();
        assert_eq!(failures, 0);
    }
}
