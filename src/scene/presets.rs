//! Material presets with cited property values.
//!
//! Thermal properties are handbook values. In the GNF model with n = 1 the plateau viscosity is
//! η0 = (J + 1) K and the material yields only above τ0, so the one jump number J carries the
//! melt (Paiva et al. 2009 §3): the yield stress τ0 is the *cold* material's strength, which keeps a
//! cold body standing under its own weight (ρ g H ≈ 1.3 kPa for a 15 cm object), K is the melt's
//! viscosity, and a hot material (small J) is Newtonian with η ≈ (J + 1) K up to strain rates of
//! τ0/η0. The molten material's own small yield stress is therefore not represented. Where a
//! property spans a range in the literature the preset takes a representative value and says so.

use serde::{Deserialize, Serialize};

/// Named material presets.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// Paraffin wax (candle wax).
    ParaffinWax,
    /// Milk chocolate.
    Chocolate,
    /// Basaltic lava (Hawaiian/Etnean basalt).
    BasalticLava,
}

/// Every material property, resolved (SI units, °C).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MaterialProperties {
    /// Rest density, kg/m³.
    pub density: f64,
    /// Yield stress τ0, Pa.
    pub yield_stress: f64,
    /// Consistency K, Pa·sⁿ.
    pub consistency: f64,
    /// Power index n.
    pub power_index: f64,
    /// J at and below the solidus.
    pub jump_solid: f64,
    /// J at and above the liquidus.
    pub jump_liquid: f64,
    /// Solidus, °C.
    pub solid_temperature: f64,
    /// Liquidus, °C.
    pub liquid_temperature: f64,
    /// Thermal conductivity, W/(m·K).
    pub conductivity: f64,
    /// Specific heat, J/(kg·K).
    pub specific_heat: f64,
    /// Latent heat of fusion, J/kg.
    pub latent_heat: f64,
}

/// Defaults for a material without a preset: paraffin wax ([`Preset::ParaffinWax`]).
pub const DEFAULT: MaterialProperties = Preset::ParaffinWax.properties();

impl Preset {
    /// The preset's property values.
    pub const fn properties(self) -> MaterialProperties {
        match self {
            // Paraffin wax. Density 880–930 kg/m³ (solid), conductivity ≈ 0.24–0.25 W/(m·K),
            // specific heat 2.1–2.9 kJ/(kg·K), latent heat ≈ 200–220 kJ/kg, melting range
            // ≈ 46–68 °C depending on grade: CRC Handbook of Chemistry and Physics and
            // Sharma et al., "Review on thermal energy storage with phase change materials",
            // Renew. Sust. Energy Rev. 13 (2009). The fully molten liquid is thin (a few mPa·s
            // at 80–100 °C); K = 0.5 Pa·s is the softened wax of a melting candle, which is what
            // shows at millimetre resolution. Solid paraffin yields at stresses of the order of
            // 1 MPa; J_solid = 1e7 makes its creep below that (η0 = 5e6 Pa·s) invisible.
            Preset::ParaffinWax => MaterialProperties {
                density: 900.0,
                yield_stress: 1.0e6,
                consistency: 0.5,
                power_index: 1.0,
                jump_solid: 1.0e7,
                jump_liquid: 10.0,
                solid_temperature: 45.0,
                liquid_temperature: 60.0,
                conductivity: 0.25,
                specific_heat: 2900.0,
                latent_heat: 2.0e5,
            },
            // Milk chocolate. Molten chocolate at 40 °C is Casson-like with yield stress
            // ≈ 5–20 Pa and plastic viscosity ≈ 1–5 Pa·s (ICA/OICC method; Beckett, "Industrial
            // Chocolate Manufacture and Use", 4th ed., 2009), mildly shear-thinning. Cocoa
            // butter form V melts at ≈ 34 °C, softening from ≈ 27 °C. Density ≈ 1270 kg/m³,
            // conductivity ≈ 0.17–0.2 W/(m·K), specific heat ≈ 1.6–2.0 kJ/(kg·K), latent heat
            // ≈ 45 kJ/kg (of the ≈ 30 % cocoa butter). The cold strength τ0 = 0.5 MPa is of the
            // order of tempered chocolate's fracture stress.
            Preset::Chocolate => MaterialProperties {
                density: 1270.0,
                yield_stress: 5.0e5,
                consistency: 3.0,
                power_index: 0.9,
                jump_solid: 1.0e6,
                jump_liquid: 5.0,
                solid_temperature: 27.0,
                liquid_temperature: 34.0,
                conductivity: 0.18,
                specific_heat: 1800.0,
                latent_heat: 4.5e4,
            },
            // Basaltic lava. Eruption-temperature basalt (≈ 1150–1200 °C liquidus, solidus
            // ≈ 1000 °C) has a viscosity of 10²–10³ Pa·s and a Bingham yield stress of
            // 10²–10³ Pa (Shaw et al. 1968 on Makaopuhi lava lake; Pinkerton & Sparks 1978 on
            // Etna, ≈ 370 Pa). Density ≈ 2600–2800 kg/m³ (dense melt), conductivity
            // ≈ 1–2 W/(m·K), specific heat ≈ 1.2 kJ/(kg·K), latent heat ≈ 400 kJ/kg
            // (Kilburn, in "Encyclopedia of Volcanoes", 2000). A cooled crust is far stronger than
            // the flowing lava's yield stress: τ0 = 1 MPa stands for it.
            Preset::BasalticLava => MaterialProperties {
                density: 2700.0,
                yield_stress: 1.0e6,
                consistency: 300.0,
                power_index: 1.0,
                jump_solid: 1.0e6,
                jump_liquid: 5.0,
                solid_temperature: 1000.0,
                liquid_temperature: 1200.0,
                conductivity: 1.5,
                specific_heat: 1200.0,
                latent_heat: 4.0e5,
            },
        }
    }
}

impl MaterialProperties {
    /// Whether η does not depend on the strain rate (τ0 = 0 and n = 1: η = K).
    pub fn is_newtonian(&self) -> bool {
        self.yield_stress == 0.0 && self.power_index == 1.0
    }
}

impl super::MaterialSpec {
    /// Resolves the spec: its own fields, then its preset's, then [`DEFAULT`].
    pub fn resolve(&self) -> MaterialProperties {
        let base = self.preset.map_or(DEFAULT, Preset::properties);
        MaterialProperties {
            density: self.density.unwrap_or(base.density),
            yield_stress: self.yield_stress.unwrap_or(base.yield_stress),
            consistency: self.consistency.unwrap_or(base.consistency),
            power_index: self.power_index.unwrap_or(base.power_index),
            jump_solid: self.jump_solid.unwrap_or(base.jump_solid),
            jump_liquid: self.jump_liquid.unwrap_or(base.jump_liquid),
            solid_temperature: self.solid_temperature.unwrap_or(base.solid_temperature),
            liquid_temperature: self.liquid_temperature.unwrap_or(base.liquid_temperature),
            conductivity: self.conductivity.unwrap_or(base.conductivity),
            specific_heat: self.specific_heat.unwrap_or(base.specific_heat),
            latent_heat: self.latent_heat.unwrap_or(base.latent_heat),
        }
    }
}
