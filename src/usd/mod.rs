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
