//! USD layers: what a layer holds ([`layer`]), its two encodings — text `.usda` ([`text`]) and the
//! binary crate format `.usdc` ([`crate_file`], with its compressions in [`coding`]) — and reading either
//! back ([`read`]). The point cache and surface mesh writers in [`crate::export`] describe each layer
//! once and pick an [`Encoding`]; the cache reader in [`crate::cache`] decodes both.

pub mod coding;
pub mod crate_file;
pub mod layer;
pub mod read;
mod read_crate;
mod read_text;
pub mod text;

use std::io::{self, Write};

pub use layer::{Attribute, Layer, Prim, Property, Specifier, Value};
pub use read::{Encoding, FieldValue, LayerData, ReadError, SpecType, read_layer};

impl Encoding {
    /// The encoding a stage file name asks for: `.usda` text; `.usdc` and `.usd` crate.
    pub fn for_file_name(name: &str) -> Option<Self> {
        match name.rsplit_once('.')?.1 {
            "usda" => Some(Encoding::Text),
            "usdc" | "usd" => Some(Encoding::Crate),
            _ => None,
        }
    }

    /// The extension of layers written in this encoding (value clips, manifests).
    pub fn extension(self) -> &'static str {
        match self {
            Encoding::Text => "usda",
            Encoding::Crate => "usdc",
        }
    }

    /// Writes `layer` in this encoding.
    pub fn write(self, w: &mut impl Write, layer: &Layer<'_>) -> io::Result<()> {
        match self {
            Encoding::Text => text::write_layer(w, layer),
            Encoding::Crate => w.write_all(&crate_file::encode_layer(layer)),
        }
    }
}

#[cfg(test)]
mod tests {
    use std::borrow::Cow;
    use std::path::Path;

    use glam::Vec3;

    use super::*;

    fn sample_layer(points: &[Vec3], ids: &[i64], widths: &[f32]) -> Layer<'static> {
        let mut prim = Prim::def("Points", "ball");
        prim.metadata.push(("customData", Value::Dictionary(vec![(Cow::Borrowed("sourceName"), Value::String("a ball".into()))])));
        prim.properties = vec![
            Property::Attribute(Attribute::declare("points", "point3f[]").with_sample(2.0, Value::Vec3fs(points.to_vec().into()))),
            Property::Attribute(Attribute::declare("ids", "int64[]").with_sample(2.0, Value::Int64s(ids.to_vec().into()))),
            Property::Attribute(Attribute::declare("widths", "float[]").with_metadata("interpolation", Value::Token("vertex".into())).with_sample(2.0, Value::Floats(widths.to_vec().into()))),
            Property::Attribute(Attribute::declare("fieldName", "token").with_default(Value::Token("surface".into()))),
            Property::Relationship { name: "field:surface".into(), targets: vec!["/World/ball".into()] },
        ];
        let mut world = Prim::def("Xform", "World");
        world.metadata.push(("clips", Value::Dictionary(vec![(Cow::Borrowed("default"), Value::Dictionary(vec![(Cow::Borrowed("active"), Value::Vec2ds(vec![[2.0, 0.0]])), (Cow::Borrowed("assetPaths"), Value::Assets(vec!["./a.usdc".into()]))]))])));
        world.children.push(prim);
        Layer { metadata: vec![("defaultPrim", Value::Token("World".into())), ("timeCodesPerSecond", Value::Double(24.0)), ("startTimeCode", Value::Double(0.1))], prims: vec![world] }
    }

    fn encode(encoding: Encoding, layer: &Layer<'_>) -> Vec<u8> {
        let mut bytes = Vec::new();
        encoding.write(&mut bytes, layer).unwrap();
        bytes
    }

    #[test]
    fn both_encodings_decode_to_the_same_fields() {
        let points: Vec<Vec3> = (0..40).map(|i| Vec3::new(i as f32 * 0.1, -0.0, 1e-30 * i as f32)).collect();
        let ids: Vec<i64> = (0..40).map(|i| 7 + 3 * i).collect();
        let widths = vec![0.004f32; 40];
        let layer = sample_layer(&points, &ids, &widths);
        let path = Path::new("sample");
        let text = read::parse_layer(&encode(Encoding::Text, &layer), path).unwrap();
        let binary = read::parse_layer(&encode(Encoding::Crate, &layer), path).unwrap();
        assert_eq!(text.specs.keys().collect::<Vec<_>>(), binary.specs.keys().collect::<Vec<_>>());
        for (spec_path, spec) in &text.specs {
            let other = &binary.specs[spec_path];
            assert_eq!(spec.spec_type, other.spec_type, "{spec_path}");
            let mut a = spec.fields.clone();
            let mut b = other.fields.clone();
            a.sort_by(|x, y| x.0.cmp(&y.0));
            b.sort_by(|x, y| x.0.cmp(&y.0));
            assert_eq!(a, b, "{spec_path}");
        }
        let Some(FieldValue::TimeSamples(samples)) = binary.field("/World/ball.points", "timeSamples") else { panic!("no points") };
        let FieldValue::Vec3fs(read) = &samples[0].1 else { panic!("not vec3s") };
        assert!(read.iter().zip(&points).all(|(r, p)| r.map(f32::to_bits) == p.to_array().map(f32::to_bits)));
        assert_eq!(binary.field("/", "startTimeCode"), Some(&FieldValue::Double(0.1)));
    }

    #[test]
    fn corrupt_layers_are_errors_not_panics() {
        let points: Vec<Vec3> = (0..20).map(|i| Vec3::splat(i as f32)).collect();
        let ids: Vec<i64> = (0..20).collect();
        let layer = sample_layer(&points, &ids, &[0.5; 20]);
        for encoding in [Encoding::Crate, Encoding::Text] {
            let bytes = encode(encoding, &layer);
            for cut in 0..bytes.len() {
                let _ = read::parse_layer(&bytes[..cut], Path::new("cut"));
            }
            for at in 0..bytes.len() {
                for flip in [0x01u8, 0x80, 0xff] {
                    let mut bad = bytes.clone();
                    bad[at] ^= flip;
                    if let Err(e) = read::parse_layer(&bad, Path::new("flipped.usdc")) {
                        assert!(e.to_string().contains("flipped.usdc"), "{e}");
                    }
                }
            }
        }
    }
}
