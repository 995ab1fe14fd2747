//! The General Newtonian Fluid viscosity of de Souza Mendes & Dutra 2004 ("Viscosity function
//! for yield-stress liquids", Appl. Rheol. 14) as used by Paiva et al. 2009 (§3.2, eq. 5–7),
//! and the jump number's dependence on temperature (Paiva et al. 2009 §4).

use crate::scene::JumpInterpolation;
use crate::scene::presets::MaterialProperties;

/// A pure power law (τ0 = 0, n < 1) is evaluated at no less than this strain rate (1/s), so that
/// its viscosity at rest is finite.
pub const MIN_STRAIN_RATE: f64 = 1.0e-9;

/// The flow-curve parameters of one material.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gnf {
    /// τ0, Pa.
    pub yield_stress: f64,
    /// K, Pa·sⁿ.
    pub consistency: f64,
    /// n.
    pub power_index: f64,
}

impl Gnf {
    /// The parameters of a resolved material.
    pub fn of(material: &MaterialProperties) -> Self {
        Self {
            yield_stress: material.yield_stress,
            consistency: material.consistency,
            power_index: material.power_index,
        }
    }

    /// γ̇1 = (τ0/K)^(1/n): the strain rate where the power-law stress equals the yield stress, 1/s.
    pub fn yield_strain_rate(&self) -> f64 {
        (self.yield_stress / self.consistency).powf(1.0 / self.power_index)
    }

    /// η0 = (J + 1) τ0 / γ̇1: the plateau viscosity at vanishing strain rate, Pa·s.
    pub fn rest_viscosity(&self, jump: f64) -> f64 {
        (jump + 1.0) * self.yield_stress / self.yield_strain_rate()
    }

    /// η(γ̇) = (1 − exp(−η0 γ̇ / τ0)) (τ0/γ̇ + K γ̇^(n−1)), Pa·s (de Souza Mendes & Dutra 2004,
    /// eq. 8). Evaluated without 0/0: with x = η0 γ̇ / τ0, the yield part is η0 (1 − e⁻ˣ)/x,
    /// which tends to η0 as γ̇ → 0. τ0 = 0 gives the power law K γ̇^(n−1).
    pub fn viscosity(&self, strain_rate: f64, jump: f64) -> f64 {
        if self.yield_stress == 0.0 {
            return self.consistency * strain_rate.max(MIN_STRAIN_RATE).powf(self.power_index - 1.0);
        }
        let rate = strain_rate.max(0.0);
        let rest = self.rest_viscosity(jump);
        let x = rest * rate / self.yield_stress;
        let one_minus_exp = -(-x).exp_m1();
        let yield_part = if x < 1.0e-8 { rest * (1.0 - 0.5 * x) } else { rest * one_minus_exp / x };
        // (1 − e⁻ˣ) K γ̇^(n−1) ~ (η0 K/τ0) γ̇ⁿ → 0 as γ̇ → 0, for every n > 0.
        let power_part = if rate > 0.0 { one_minus_exp * self.consistency * rate.powf(self.power_index - 1.0) } else { 0.0 };
        yield_part + power_part
    }

    /// τ(γ̇) = η(γ̇) γ̇ = (1 − exp(−η0 γ̇/τ0)) (τ0 + K γ̇ⁿ), Pa: the flow curve.
    pub fn stress(&self, strain_rate: f64, jump: f64) -> f64 {
        self.viscosity(strain_rate, jump) * strain_rate
    }
}

/// The jump number J at temperature `temperature` (°C).
///
/// u = clamp((T − T_solid)/(T_liquid − T_solid), 0, 1); linear: J = (1 − u) J_solid + u J_liquid
/// (Paiva et al. 2009); log: ln(1 + J) is linear in u.
pub fn jump_number(material: &MaterialProperties, interpolation: JumpInterpolation, temperature: f64) -> f64 {
    let u = melt_fraction(material, temperature);
    match interpolation {
        JumpInterpolation::Linear => (1.0 - u) * material.jump_solid + u * material.jump_liquid,
        JumpInterpolation::Log => {
            let (a, b) = (material.jump_solid.ln_1p(), material.jump_liquid.ln_1p());
            ((1.0 - u) * a + u * b).exp_m1()
        }
    }
}

/// u = clamp((T − T_solid)/(T_liquid − T_solid), 0, 1): 0 solid, 1 liquid (exported as `phase`).
pub fn melt_fraction(material: &MaterialProperties, temperature: f64) -> f64 {
    ((temperature - material.solid_temperature) / (material.liquid_temperature - material.solid_temperature)).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    const WAX: Gnf = Gnf { yield_stress: 100.0, consistency: 0.5, power_index: 1.0 };

    #[test]
    fn rest_limit_is_the_plateau_viscosity() {
        for jump in [0.0, 10.0, 1e6, 1e8] {
            let rest = WAX.rest_viscosity(jump);
            let eta = WAX.viscosity(0.0, jump);
            assert!((eta - rest).abs() <= 1e-9 * rest, "J={jump}: {eta} vs {rest}");
            // Just above the floor the series and the closed form agree.
            let eta = WAX.viscosity(1e-6, jump);
            let exact = (1.0 - (-rest * 1e-6 / 100.0f64).exp()) * (100.0 / 1e-6 + 0.5);
            assert!((eta - exact).abs() <= 1e-6 * exact, "J={jump}: {eta} vs {exact}");
        }
    }

    #[test]
    fn power_law_and_newtonian_limits() {
        let power = Gnf { yield_stress: 0.0, consistency: 2.0, power_index: 0.5 };
        assert!((power.viscosity(4.0, 10.0) - 2.0 * 4.0f64.powf(-0.5)).abs() < 1e-12);
        let newtonian = Gnf { yield_stress: 0.0, consistency: 0.3, power_index: 1.0 };
        for rate in [1e-6, 1.0, 1e4] {
            assert_eq!(newtonian.viscosity(rate, 5.0), 0.3);
        }
    }

    #[test]
    fn high_strain_rate_tends_to_bingham() {
        // γ̇ ≫ τ0/η0: the exponential is gone and η = τ0/γ̇ + K γ̇^(n−1).
        let rate = 1e3;
        let eta = WAX.viscosity(rate, 1e6);
        assert!((eta - (100.0 / rate + 0.5)).abs() < 1e-12);
    }

    #[test]
    fn large_jump_approaches_the_bingham_flow_curve() {
        // As J → ∞ the stress tends to τ0 + K γ̇ⁿ at any fixed strain rate.
        for rate in [1e-3, 1e-1, 10.0] {
            let bingham = 100.0 + 0.5 * rate;
            let error = |jump: f64| (WAX.stress(rate, jump) - bingham).abs() / bingham;
            assert!(error(1e8) < 1e-12, "rate {rate}: {}", error(1e8));
            assert!(error(10.0) > error(1e3));
        }
    }

    #[test]
    fn jump_interpolation() {
        let m = crate::scene::presets::MaterialProperties { jump_solid: 1e6, ..crate::scene::presets::DEFAULT };
        assert_eq!(jump_number(&m, JumpInterpolation::Linear, 0.0), 1e6);
        assert_eq!(jump_number(&m, JumpInterpolation::Linear, 100.0), 10.0);
        let mid = jump_number(&m, JumpInterpolation::Linear, 52.5);
        assert!((mid - 0.5 * (1e6 + 10.0)).abs() < 1e-6);
        let mid = jump_number(&m, JumpInterpolation::Log, 52.5);
        assert!((mid - ((1e6f64 + 1.0).sqrt() * 11f64.sqrt() - 1.0)).abs() < 1e-6 * mid);
    }
}
