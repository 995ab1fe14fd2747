//! Exact solutions of the reference cases (`shared/REFERENCES.md`), written independently of the
//! solver: series sums, the error function and the GNF flow curve. Each series is summed until
//! its terms fall below round-off; the unit tests check the values REFERENCES.md prints.

use std::f64::consts::PI;

/// erf(x), accurate to ≈ 1e-15 (absolute): the Maclaurin series for |x| ≤ 2.5, where its
/// largest term is under e^(x²) ≈ 520 so cancellation costs under three digits, and the
/// continued fraction of erfc beyond (Abramowitz & Stegun 7.1.5 and 7.1.14).
pub fn erf(x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    if x.abs() > 2.5 {
        return x.signum() * (1.0 - erfc_continued_fraction(x.abs()));
    }
    // erf x = 2/√π Σ (−1)ⁿ x^(2n+1) / (n! (2n+1)).
    let x2 = x * x;
    let mut power = x;
    let mut sum = 0.0;
    for n in 0..200 {
        let term = power / (2 * n + 1) as f64;
        sum += term;
        if term.abs() < 1e-17 * sum.abs() {
            break;
        }
        power *= -x2 / (n + 1) as f64;
    }
    2.0 / PI.sqrt() * sum
}

/// erfc(x) for x > 2.5: e^(−x²)/√π · 1/(x + (1/2)/(x + 1/(x + (3/2)/(x + …)))), evaluated
/// backwards from a depth where it has converged to round-off.
fn erfc_continued_fraction(x: f64) -> f64 {
    let mut tail = 0.0;
    for k in (1..=80).rev() {
        tail = (0.5 * k as f64) / (x + tail);
    }
    (-x * x).exp() / PI.sqrt() / (x + tail)
}

/// Sums `term(n)` for n = first, first + step, … until a term whose decay factor
/// `decay(n)` is below 1e-18 (the terms of every series here are bounded by a constant times it).
fn sum_series(first: u32, step: u32, decay: impl Fn(f64) -> f64, term: impl Fn(f64) -> f64) -> f64 {
    let mut sum = 0.0;
    let mut n = first;
    loop {
        let nf = f64::from(n);
        sum += term(nf);
        if decay(nf) < 1e-18 || n > 200_000 {
            return sum;
        }
        n += step;
    }
}

/// H1: slab 0 ≤ x ≤ L between walls at `left` and `right` (°C), initially at `initial`, at
/// Fourier number `fourier` = α t / L².
pub fn slab_temperature(x: f64, length: f64, fourier: f64, initial: f64, left: f64, right: f64) -> f64 {
    let steady = left + (right - left) * x / length;
    let transient = sum_series(
        1,
        1,
        |n| (-n * n * PI * PI * fourier).exp(),
        |n| {
            let sign = if n as u64 % 2 == 0 { 1.0 } else { -1.0 };
            let b = 2.0 / (n * PI) * ((initial - left) - sign * (initial - right));
            b * (n * PI * x / length).sin() * (-n * n * PI * PI * fourier).exp()
        },
    );
    steady + transient
}

/// H2 (one factor of the cube): S(x) = Σ_{n odd} 4/(nπ) sin(nπx/L) exp(−n²π² Fo).
pub fn cube_factor(x: f64, length: f64, fourier: f64) -> f64 {
    sum_series(
        1,
        2,
        |n| (-n * n * PI * PI * fourier).exp(),
        |n| 4.0 / (n * PI) * (n * PI * x / length).sin() * (-n * n * PI * PI * fourier).exp(),
    )
}

/// H2 cube of side L with all faces at T_w: θ = (T − T_w)/(T0 − T_w) = S(x) S(y) S(z), the
/// cube spanning [0, L]³.
pub fn cube_theta(point: [f64; 3], length: f64, fourier: f64) -> f64 {
    point.iter().map(|&c| cube_factor(c, length, fourier)).product()
}

/// H2 sphere of radius R with its surface at T_w: θ(r) = 2 Σ (−1)^(n+1) (R/(nπr)) sin(nπr/R)
/// exp(−n²π² Fo), Fo = αt/R²; at r = 0 the factor (R/(nπr)) sin(nπr/R) is 1.
pub fn sphere_theta(radius_fraction: f64, fourier: f64) -> f64 {
    sum_series(
        1,
        1,
        |n| (-n * n * PI * PI * fourier).exp(),
        |n| {
            let sign = if n as u64 % 2 == 1 { 1.0 } else { -1.0 };
            let arg = n * PI * radius_fraction;
            let shape = if arg.abs() < 1e-8 { 1.0 } else { arg.sin() / arg };
            2.0 * sign * shape * (-n * n * PI * PI * fourier).exp()
        },
    )
}

/// H3: a Gaussian pulse T = T∞ + ΔT (σ0²/σ²)^(3/2) exp(−r²/(2σ²)), σ² = σ0² + 2αt.
pub fn gaussian_pulse(distance_squared: f64, time: f64, diffusivity: f64, sigma0: f64, amplitude: f64, background: f64) -> f64 {
    let sigma2 = sigma0 * sigma0 + 2.0 * diffusivity * time;
    background + amplitude * (sigma0 * sigma0 / sigma2).powf(1.5) * (-distance_squared / (2.0 * sigma2)).exp()
}

/// One side of H4: a semi-infinite block.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HalfSpace {
    /// Initial temperature, °C.
    pub temperature: f64,
    /// Conductivity k, W/(m·K).
    pub conductivity: f64,
    /// Density ρ, kg/m³.
    pub density: f64,
    /// Specific heat c_p, J/(kg·K).
    pub specific_heat: f64,
}

impl HalfSpace {
    /// Effusivity e = √(k ρ c_p).
    pub fn effusivity(&self) -> f64 {
        (self.conductivity * self.density * self.specific_heat).sqrt()
    }

    /// Diffusivity α = k/(ρ c_p), m²/s.
    pub fn diffusivity(&self) -> f64 {
        self.conductivity / (self.density * self.specific_heat)
    }
}

/// H4: the constant interface temperature T_i = (e1 T1 + e2 T2)/(e1 + e2).
pub fn contact_interface(left: HalfSpace, right: HalfSpace) -> f64 {
    let (e1, e2) = (left.effusivity(), right.effusivity());
    (e1 * left.temperature + e2 * right.temperature) / (e1 + e2)
}

/// H4: T(x, t) for `left` on x < 0 and `right` on x > 0, in contact from t = 0.
pub fn contact_temperature(x: f64, time: f64, left: HalfSpace, right: HalfSpace) -> f64 {
    let interface = contact_interface(left, right);
    let side = if x < 0.0 { left } else { right };
    interface + (side.temperature - interface) * erf(x.abs() / (2.0 * (side.diffusivity() * time).sqrt()))
}

/// V1: start-up plane Poiseuille between no-slip plates y = 0 and y = L under body force F.
pub fn poiseuille_velocity(y: f64, time: f64, length: f64, kinematic_viscosity: f64, force: f64) -> f64 {
    let steady = force / (2.0 * kinematic_viscosity) * y * (length - y);
    let decay = |m: f64| (-m * m * PI * PI * kinematic_viscosity * time / (length * length)).exp();
    let transient = sum_series(
        1,
        2,
        decay,
        |m| 4.0 * force * length * length / (kinematic_viscosity * PI.powi(3) * m.powi(3)) * (m * PI * y / length).sin() * decay(m),
    );
    steady - transient
}

/// V2: start-up Couette flow, plate y = 0 fixed and y = L moving at `plate_speed`.
pub fn couette_velocity(y: f64, time: f64, length: f64, kinematic_viscosity: f64, plate_speed: f64) -> f64 {
    let decay = |n: f64| (-n * n * PI * PI * kinematic_viscosity * time / (length * length)).exp();
    plate_speed * y / length
        + sum_series(1, 1, decay, |n| {
            let sign = if n as u64 % 2 == 0 { 1.0 } else { -1.0 };
            2.0 * plate_speed / (n * PI) * sign * (n * PI * y / length).sin() * decay(n)
        })
}

/// The GNF flow curve τ(γ̇) = (1 − exp(−η0 γ̇/τ0)) (τ0 + K γ̇ⁿ), η0 = (J + 1) τ0/γ̇1,
/// γ̇1 = (τ0/K)^(1/n) (de Souza Mendes & Dutra 2004), Pa; τ0 = 0 gives the power law K γ̇ⁿ.
pub fn gnf_stress(strain_rate: f64, yield_stress: f64, consistency: f64, power_index: f64, jump: f64) -> f64 {
    if yield_stress == 0.0 {
        return consistency * strain_rate.powf(power_index);
    }
    let yield_rate = (yield_stress / consistency).powf(1.0 / power_index);
    let rest_viscosity = (jump + 1.0) * yield_stress / yield_rate;
    (1.0 - (-rest_viscosity * strain_rate / yield_stress).exp()) * (yield_stress + consistency * strain_rate.powf(power_index))
}

/// V4: Bingham plug flow between walls y = ±H under pressure gradient G, plastic viscosity μ_p
/// and yield stress τ0 (flow only if G H > τ0).
pub fn bingham_velocity(y: f64, half_width: f64, gradient: f64, plastic_viscosity: f64, yield_stress: f64) -> f64 {
    let plug = (yield_stress / gradient).min(half_width);
    let scale = gradient / (2.0 * plastic_viscosity);
    if y.abs() <= plug {
        scale * (half_width - plug).powi(2)
    } else {
        scale * ((half_width * half_width - y * y) - 2.0 * plug * (half_width - y.abs()))
    }
}

/// The incline: steady free-surface Bingham flow of a layer of depth `depth` on a plane, y up
/// from the plane, under the driving stress gradient G = ρ g sin θ. The shear stress G (h − y)
/// exceeds τ0 below y0 = h − τ0/G, so a plug of depth τ0/G rides on the surface at
/// G y0²/(2 μ_p) over a sheared layer u = G (y0 y − y²/2)/μ_p (no flow if G h ≤ τ0).
pub fn incline_bingham_velocity(y: f64, depth: f64, gradient: f64, plastic_viscosity: f64, yield_stress: f64) -> f64 {
    let yielded = (depth - yield_stress / gradient).max(0.0);
    let y = y.clamp(0.0, yielded);
    gradient * (yielded * y - 0.5 * y * y) / plastic_viscosity
}

/// The slump s' = (H − h)/H of a Bingham cylinder H = D released on a plane, in the
/// lubrication-free (Pashias et al. 1996, J. Rheol. 40) form s' = 1 − 2τ'(1 − ln 2τ') with the
/// dimensionless yield stress τ' = τ0/(ρ g H); no slump from τ' = 1/2 on.
pub fn pashias_slump(dimensionless_yield_stress: f64) -> f64 {
    let twice = 2.0 * dimensionless_yield_stress;
    if twice >= 1.0 { 0.0 } else { 1.0 - twice * (1.0 - twice.ln()) }
}

/// The growth rate of r_N⁸, m⁸/s, of Huppert's (1982, J. Fluid Mech. 121, eq. 3.9)
/// axisymmetric viscous gravity current of fixed volume V (m³) and kinematic viscosity ν (m²/s)
/// on a no-slip plane under gravity g (m/s²): r_N = η_N (g V³/(3ν))^⅛ t^⅛ with
/// η_N⁸ = 1024/(81π³) (η_N = 0.894), so r_N⁸ = 1024/(243π³) g V³ t/ν = 0.13591 g V³ t/ν, from a
/// virtual origin in time.
pub fn huppert_front_rate(gravity: f64, volume: f64, kinematic_viscosity: f64) -> f64 {
    1024.0 / (243.0 * std::f64::consts::PI.powi(3)) * gravity * volume.powi(3) / kinematic_viscosity
}

/// The front r_N (m) at each of `times` (s, ascending) of a viscous gravity current released as
/// a cylinder of radius `radius` and height `height` (m), from the axisymmetric lubrication
/// equation Huppert's similarity solution solves (1982, eq. 2.4),
/// ∂h/∂t = g/(3ν) (1/r) ∂/∂r (r h³ ∂h/∂r), by explicit finite volumes on `cells` cells over
/// at least twice the radius Huppert's rate gives at the last time (the cylinder's edge on a
/// face), on a precursor film 10⁻⁵ of the height thick (the moving front's usual
/// regularisation). The front is where h falls to 1 % of its
/// height on the axis, interpolated between cells; the second-moment front is √(7⟨r²⟩/3) of
/// the volume above the film, the r_N that Huppert's profile (1 − r²/r_N²)^⅓ has for that
/// moment. It answers whether Huppert's asymptotic rate already holds over a finite window after
/// a release from rest: from the validate case's cylinder both fronts give r_N⁸ a slope within
/// 1 % of it over 2–6 s.
pub fn huppert_lubrication_fronts(gravity: f64, kinematic_viscosity: f64, radius: f64, height: f64, times: &[f64], cells: usize) -> Vec<LubricationFront> {
    let volume = std::f64::consts::PI * radius * radius * height;
    let last = times.last().copied().unwrap_or(0.0);
    let extent = 2.0 * (huppert_front_rate(gravity, volume, kinematic_viscosity) * last).powf(0.125).max(radius);
    // The cylinder's edge on a cell face, so the grid holds its volume exactly.
    let width = radius / (cells as f64 * radius / extent).ceil();
    let film = 1e-5 * height;
    let centre = |k: usize| (k as f64 + 0.5) * width;
    let mut thickness: Vec<f64> = (0..cells).map(|k| if centre(k) < radius { height } else { film }).collect();
    // r q at the interior faces, m³/s per radian.
    let mut flux = vec![0.0; cells + 1];
    let coefficient = gravity / (3.0 * kinematic_viscosity);
    let mut time = 0.0;
    let mut fronts = Vec::with_capacity(times.len());
    for &until in times {
        while time < until {
            let mut fastest = 0.0f64;
            for k in 1..cells {
                let face = 0.5 * (thickness[k - 1] + thickness[k]);
                let diffusivity = coefficient * face.powi(3);
                fastest = fastest.max(diffusivity);
                flux[k] = -diffusivity * (thickness[k] - thickness[k - 1]) / width * (k as f64 * width);
            }
            // Explicit diffusion is stable below ½ dr²/D; a fifth keeps the front smooth.
            let dt = (0.2 * width * width / fastest).min(until - time);
            for k in 0..cells {
                thickness[k] = (thickness[k] - dt * (flux[k + 1] - flux[k]) / (centre(k) * width)).max(film);
            }
            time += dt;
        }
        let threshold = 0.01 * thickness[0];
        let edge = (0..cells - 1).rev().find(|&k| thickness[k] > threshold).unwrap_or(0);
        let front = centre(edge) + (thickness[edge] - threshold) / (thickness[edge] - thickness[edge + 1]) * width;
        // Each cell's volume per radian and width, above the film.
        let cell_volume = |k: usize| (thickness[k] - film) * centre(k);
        let mean_square = (0..cells).map(|k| cell_volume(k) * centre(k) * centre(k)).sum::<f64>() / (0..cells).map(cell_volume).sum::<f64>();
        fronts.push(LubricationFront { front, moment_front: (7.0 / 3.0 * mean_square).sqrt() });
    }
    fronts
}

/// The front of a lubrication current at one time ([`huppert_lubrication_fronts`]), m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LubricationFront {
    /// Where the height falls to 1 % of its height on the axis.
    pub front: f64,
    /// √(7⟨r²⟩/3) of the current's volume: Huppert's r_N for that second moment.
    pub moment_front: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The validate case's cylinder (R0 = H = 6.8 cm, ν = 0.1 m²/s): the lubrication front's
    /// r_N⁸ grows at Huppert's rate over 2–6 s to within 2 % (measured 1.038 on 200 cells,
    /// 1.0099 on 400, 1.0081 on 800), and r_N at 6 s is Huppert's from t = 0 to 1 % (0.1296 m
    /// against 0.1291 on 400 cells). The second-moment front's slope is Huppert's within 1 %
    /// (0.998 on 400 cells in an independent NumPy transcription of the same scheme).
    #[test]
    fn lubrication_current_spreads_at_hupperts_rate() {
        let (g, nu, r0) = (9.81, 0.1, 0.068);
        let times: Vec<f64> = (8..=24).map(|k| 0.25 * f64::from(k)).collect();
        let fronts = huppert_lubrication_fronts(g, nu, r0, r0, &times, 400);
        let slope_of = |radius: &dyn Fn(&LubricationFront) -> f64| {
            let points: Vec<(f64, f64)> = times.iter().zip(&fronts).map(|(&t, f)| (t, radius(f).powi(8))).collect();
            crate::validate::cases::least_squares_slope(&points)
        };
        let rate = huppert_front_rate(g, std::f64::consts::PI * r0.powi(3), nu);
        let (slope, moment_slope) = (slope_of(&|f| f.front), slope_of(&|f| f.moment_front));
        let last = fronts.last().map_or(0.0, |f| f.front);
        eprintln!("lubrication: r_N⁸ slope / Huppert's {:.4} (second moment {:.4}), r_N(6 s) {last:.4} m", slope / rate, moment_slope / rate);
        assert!((slope / rate - 1.0).abs() < 0.02, "slope / Huppert's {}", slope / rate);
        assert!((moment_slope / rate - 1.0).abs() < 0.01, "second-moment slope / Huppert's {}", moment_slope / rate);
        assert!((last / (rate * 6.0).powf(0.125) - 1.0).abs() < 0.01, "r_N(6 s) {last}");
    }

    #[test]
    fn huppert_rate_has_the_papers_coefficient() {
        // Huppert's η_N = 0.894 (to its 3 digits) and the 0.13591 (to its 5).
        let coefficient = huppert_front_rate(1.0, 1.0, 1.0);
        assert!((coefficient - 0.13591).abs() < 5e-6, "{coefficient}");
        assert!(((3.0 * coefficient).powf(0.125) - 0.894).abs() < 5e-4);
    }

    #[test]
    fn erf_matches_tabulated_values() {
        // Abramowitz & Stegun Table 7.1 and its erfc complement.
        for (x, value) in [
            (0.0, 0.0),
            (0.1, 0.112_462_916_018_284_9),
            (0.5, 0.520_499_877_813_046_5),
            (1.0, 0.842_700_792_949_714_9),
            (2.0, 0.995_322_265_018_952_7),
            (2.5, 0.999_593_047_982_555),
            (3.0, 0.999_977_909_503_001_4),
        ] {
            assert!((erf(x) - value).abs() < 1e-14, "erf({x}) = {} vs {value}", erf(x));
            assert!((erf(-x) + value).abs() < 1e-14);
        }
        // erfc(3) = 2.209049699858544e-5, erfc(4) = 1.541725790028002e-8.
        assert!(((1.0 - erf(3.0)) - 2.209_049_699_858_544e-5).abs() < 1e-15);
        assert!((erfc_continued_fraction(4.0) - 1.541_725_790_028_002e-8).abs() < 1e-20);
    }

    #[test]
    fn cube_centre_matches_references() {
        for (fourier, value) in [(0.02, 0.9273), (0.05, 0.4607), (0.10, 0.1068), (0.20, 0.00553)] {
            let centre = cube_theta([0.5, 0.5, 0.5], 1.0, fourier);
            let tolerance = if value < 0.01 { 5e-6 } else { 5e-5 };
            assert!((centre - value).abs() < tolerance, "Fo {fourier}: {centre} vs {value}");
        }
    }

    #[test]
    #[expect(clippy::approx_constant, reason = "0.7071 is REFERENCES.md's tabulated centre value at Fo 0.1, not 1/√2")]
    fn sphere_centre_matches_references() {
        for (fourier, value) in [(0.05, 0.9660), (0.1, 0.7071), (0.2, 0.2771), (0.5, 0.01438)] {
            let centre = sphere_theta(0.0, fourier);
            let tolerance = if value < 0.1 { 5e-6 } else { 5e-5 };
            assert!((centre - value).abs() < tolerance, "Fo {fourier}: {centre} vs {value}");
        }
        // The surface is at the wall temperature once t > 0.
        assert!(sphere_theta(1.0, 0.05).abs() < 1e-9);
    }

    #[test]
    fn slab_reaches_the_linear_profile_and_starts_at_t0() {
        let (l, t0, tl, tr) = (0.02, 20.0, 80.0, 20.0);
        for x in [0.002, 0.01, 0.015] {
            let steady = tl + (tr - tl) * x / l;
            assert!((slab_temperature(x, l, 5.0, t0, tl, tr) - steady).abs() < 1e-9);
            // Inside the slab at Fo → 0 the series sums to T0 (its Fourier sine series).
            assert!((slab_temperature(x, l, 1e-7, t0, tl, tr) - t0).abs() < 0.05, "x {x}");
        }
    }

    #[test]
    fn gaussian_peak_ratio_at_twice_the_variance() {
        let alpha = 0.25 / (900.0 * 2500.0);
        let ratio = (gaussian_pulse(0.0, 112.0, alpha, 0.005, 60.0, 20.0) - 20.0) / 60.0;
        assert!((ratio - 0.354).abs() < 0.002, "{ratio}");
    }

    #[test]
    fn contact_interface_is_the_effusivity_mean() {
        let wax = |t| HalfSpace { temperature: t, conductivity: 0.25, density: 900.0, specific_heat: 2500.0 };
        assert!((contact_interface(wax(80.0), wax(20.0)) - 50.0).abs() < 1e-12);
        assert!((contact_temperature(1e-9, 10.0, wax(80.0), wax(20.0)) - 50.0).abs() < 1e-4);
        let conductor = HalfSpace { conductivity: 1.0, ..wax(20.0) };
        // e2 = 2 e1: T_i = (80 + 2·20)/3 = 40.
        assert!((contact_interface(wax(80.0), conductor) - 40.0).abs() < 1e-12);
        assert!((contact_temperature(-1.0, 10.0, wax(80.0), conductor) - 80.0).abs() < 1e-9);
    }

    #[test]
    fn poiseuille_centre_line_matches_morris() {
        let (l, nu, f) = (1e-3f64, 1e-6f64, 2e-4f64);
        let u_max = f * l * l / (8.0 * nu);
        assert!((u_max - 2.5e-5).abs() < 1e-15);
        for (t, value) in [(0.0225, 0.1786), (0.045, 0.3388), (0.1125, 0.6600), (0.225, 0.8880), (1.0, 0.9999)] {
            let ratio = poiseuille_velocity(0.5 * l, t, l, nu, f) / u_max;
            assert!((ratio - value).abs() < 2e-4, "t {t}: {ratio} vs {value}");
        }
    }

    #[test]
    fn couette_starts_at_rest_and_ends_linear() {
        let (l, nu, v0) = (1e-3, 1e-6, 1e-3);
        assert!((couette_velocity(0.5 * l, 10.0, l, nu, v0) - 0.5 * v0).abs() < 1e-12);
        assert!(couette_velocity(0.5 * l, 1e-6, l, nu, v0).abs() < 2e-3 * v0);
    }

    #[test]
    fn gnf_flow_curve_limits() {
        // Large J: Bingham τ0 + K γ̇; small rates: η0 γ̇.
        let bingham = 100.0 + 0.5 * 10.0;
        assert!((gnf_stress(10.0, 100.0, 0.5, 1.0, 1e8) - bingham).abs() < 1e-9 * bingham);
        let rest = (10.0 + 1.0) * 100.0 / 200.0;
        assert!((gnf_stress(1e-9, 100.0, 0.5, 1.0, 10.0) - rest * 1e-9).abs() < 1e-6 * rest * 1e-9);
    }

    #[test]
    fn bingham_plug_of_the_reference_channel() {
        // H = 5 mm, μp = 1, τ0 = 5, G = 2000: y0 = H/2, plug speed G (H − y0)²/(2 μp) = 6.25e-3 m/s.
        let plug = bingham_velocity(0.0, 0.005, 2000.0, 1.0, 5.0);
        assert!((plug - 6.25e-3).abs() < 1e-15);
        assert!(bingham_velocity(0.005, 0.005, 2000.0, 1.0, 5.0).abs() < 1e-15);
        // Continuous at the plug edge.
        assert!((bingham_velocity(0.0025 + 1e-12, 0.005, 2000.0, 1.0, 5.0) - plug).abs() < 1e-9);
    }
}
