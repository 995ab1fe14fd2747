//! Preconditioned conjugate gradients (Hestenes & Stiefel 1952; Saad, "Iterative Methods for
//! Sparse Linear Systems", 2003, Algorithm 9.1), matrix-free, for the implicit solves: viscosity
//! ([`super::implicit_viscosity`], 3-vectors, block Jacobi) and heat ([`super::implicit_heat`],
//! scalars, Jacobi).
//!
//! The inner product is weighted, ⟨a, b⟩ = Σᵢ wᵢ aᵢ·bᵢ in f64 (the masses for viscosity, whose
//! operator is symmetric in that product; 1 for heat), and every sum is [`ordered_sum`]'s, so a
//! solve gives the same bits whatever the thread count. One pass per iteration updates the
//! solution, the residual and the preconditioned residual and sums ⟨r, z⟩ and ⟨r, r⟩ chunk by
//! chunk in [`ordered_sum`]'s order, so it gives the bits of separate passes.

use glam::Vec3;
use rayon::prelude::*;

use super::sum::{CHUNK, ordered_sum};

/// An unknown of one row: the arithmetic CG needs.
pub trait Element: Copy + Send + Sync {
    /// The type of the step lengths α and β.
    type Scalar: Copy + Send + Sync;
    /// The zero element.
    const ZERO: Self;
    /// A step length in the element's precision.
    fn scalar(value: f64) -> Self::Scalar;
    /// self + s · other.
    fn add_scaled(self, s: Self::Scalar, other: Self) -> Self;
    /// self − s · other.
    fn sub_scaled(self, s: Self::Scalar, other: Self) -> Self;
    /// self · other, in f64.
    fn dot(self, other: Self) -> f64;
}

impl Element for f64 {
    type Scalar = f64;
    const ZERO: Self = 0.0;
    fn scalar(value: f64) -> f64 {
        value
    }
    fn add_scaled(self, s: f64, other: f64) -> f64 {
        self + s * other
    }
    fn sub_scaled(self, s: f64, other: f64) -> f64 {
        self - s * other
    }
    fn dot(self, other: f64) -> f64 {
        self * other
    }
}

impl Element for Vec3 {
    type Scalar = f32;
    const ZERO: Self = Vec3::ZERO;
    fn scalar(value: f64) -> f32 {
        value as f32
    }
    fn add_scaled(self, s: f32, other: Vec3) -> Vec3 {
        self + s * other
    }
    fn sub_scaled(self, s: f32, other: Vec3) -> Vec3 {
        self - s * other
    }
    fn dot(self, other: Vec3) -> f64 {
        f64::from(Vec3::dot(self, other))
    }
}

/// A symmetric positive definite system in the weighted inner product, with its preconditioner.
pub trait Operator: Sync {
    /// The unknown of one row.
    type Element: Element;
    /// out = A x. Rows that are not unknowns (given values) get zero.
    fn apply(&self, x: &[Self::Element], out: &mut [Self::Element]);
    /// (B⁻¹ r)ᵢ: the preconditioner on row i's residual.
    fn precondition(&self, i: usize, residual: Self::Element) -> Self::Element;
    /// wᵢ of the inner product.
    fn weight(&self, i: usize) -> f64;
}

/// Working vectors of a solve, reused between steps.
#[derive(Debug)]
pub struct Vectors<E> {
    /// r = b − A x; the caller fills it with the initial guess's residual.
    pub residual: Vec<E>,
    /// The search direction d.
    pub direction: Vec<E>,
    /// z = B⁻¹ r.
    pub preconditioned: Vec<E>,
    /// A d.
    pub product: Vec<E>,
}

impl<E> Default for Vectors<E> {
    fn default() -> Self {
        Self { residual: Vec::new(), direction: Vec::new(), preconditioned: Vec::new(), product: Vec::new() }
    }
}

impl<E: Element> Vectors<E> {
    /// Bytes per row: the four vectors.
    pub const BYTES_PER_ROW: usize = 4 * size_of::<E>();

    /// Sizes every vector for `rows` rows (new entries zero).
    pub fn resize(&mut self, rows: usize) {
        for v in [&mut self.residual, &mut self.direction, &mut self.preconditioned, &mut self.product] {
            v.resize(rows, E::ZERO);
        }
    }
}

/// Stopping rule of a solve.
#[derive(Debug, Clone, Copy)]
pub struct Stop {
    /// Stop at ‖r‖ ≤ tolerance · the right-hand side's norm.
    pub tolerance: f64,
    /// Iteration cap.
    pub max_iterations: u32,
    /// The right-hand side's norm; `None`: the initial residual's.
    pub rhs_norm: Option<f64>,
}

/// The outcome of one solve.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SolveReport {
    /// CG iterations taken.
    pub iterations: u32,
    /// Final ‖r‖/‖b‖ in the weighted norm (0 when b is zero).
    pub relative_residual: f64,
}

/// ⟨a, b⟩ = Σᵢ wᵢ aᵢ·bᵢ.
pub fn inner<O: Operator>(operator: &O, a: &[O::Element], b: &[O::Element]) -> f64 {
    ordered_sum(a.len(), |i| operator.weight(i) * a[i].dot(b[i]))
}

/// Solves A x = b from the initial guess in `solution`, whose residual b − A x the caller has put
/// in `vectors.residual`, until ‖r‖ ≤ tolerance ‖b‖, the cap, or a direction of non-positive
/// curvature (round-off at convergence).
///
/// Reads `operator`, `stop` and `vectors.residual`; writes `solution` and every vector.
pub fn solve<O: Operator>(operator: &O, stop: Stop, solution: &mut [O::Element], vectors: &mut Vectors<O::Element>) -> SolveReport {
    let Vectors { residual, direction, preconditioned, product } = vectors;
    preconditioned.par_iter_mut().enumerate().for_each(|(i, z)| *z = operator.precondition(i, residual[i]));
    direction.copy_from_slice(preconditioned);
    let mut rz = inner(operator, residual, preconditioned);
    let mut residual_norm = inner(operator, residual, residual).sqrt();
    let rhs_norm = stop.rhs_norm.filter(|&norm| norm > 0.0).unwrap_or(residual_norm);
    if rhs_norm == 0.0 {
        return SolveReport::default();
    }
    let mut iterations = 0;
    while residual_norm > stop.tolerance * rhs_norm && iterations < stop.max_iterations {
        operator.apply(direction, product);
        let curvature = inner(operator, direction, product);
        if curvature <= 0.0 {
            break;
        }
        let alpha = O::Element::scalar(rz / curvature);
        let (rz_next, residual_squared) = update(operator, alpha, direction, product, solution, residual, preconditioned);
        let beta = O::Element::scalar(rz_next / rz);
        rz = rz_next;
        direction.par_iter_mut().zip(preconditioned.par_iter()).for_each(|(d, z)| *d = z.add_scaled(beta, *d));
        residual_norm = residual_squared.sqrt();
        iterations += 1;
    }
    SolveReport { iterations, relative_residual: residual_norm / rhs_norm }
}

/// One pass of an iteration: x += α d, r −= α A d, z = B⁻¹ r; returns (⟨r, z⟩, ⟨r, r⟩). The sums
/// are [`inner`]'s, chunk for chunk and term for term (each chunk folded from −0 as
/// `Iterator::sum` folds), so the fused pass gives the bits of the separate passes.
fn update<O: Operator>(
    operator: &O,
    alpha: <O::Element as Element>::Scalar,
    direction: &[O::Element],
    product: &[O::Element],
    solution: &mut [O::Element],
    residual: &mut [O::Element],
    preconditioned: &mut [O::Element],
) -> (f64, f64) {
    let chunks = solution.par_chunks_mut(CHUNK).zip(residual.par_chunks_mut(CHUNK)).zip(preconditioned.par_chunks_mut(CHUNK));
    let partial: Vec<(f64, f64)> = chunks
        .zip(direction.par_chunks(CHUNK).zip(product.par_chunks(CHUNK)))
        .enumerate()
        .map(|(chunk, (((x, r), z), (d, p)))| {
            let (mut rz, mut rr) = (-0.0f64, -0.0f64);
            let rows = x.iter_mut().zip(r.iter_mut()).zip(z.iter_mut()).zip(d.iter().zip(p));
            for (k, (((x, r), z), (d, p))) in rows.enumerate() {
                let i = chunk * CHUNK + k;
                *x = x.add_scaled(alpha, *d);
                *r = r.sub_scaled(alpha, *p);
                *z = operator.precondition(i, *r);
                let w = operator.weight(i);
                rz += w * r.dot(*z);
                rr += w * r.dot(*r);
            }
            (rz, rr)
        })
        .collect();
    (partial.iter().map(|p| p.0).sum(), partial.iter().map(|p| p.1).sum())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A chain of rows, (A x)ᵢ = xᵢ + (k/wᵢ) Σ_{j = i ± 1} (xᵢ − xⱼ): W A = W + k L is symmetric
    /// positive definite, so A is in the weighted product ⟨a, b⟩ = Σ wᵢ aᵢ·bᵢ. Over three chunks,
    /// with weights that grow along it by a factor of four.
    struct Chain {
        weight: Vec<f64>,
        coupling: f64,
    }

    impl Chain {
        fn new(coupling: f64) -> Self {
            let n = 2 * CHUNK + 1000;
            Self { weight: (0..n).map(|i| 1.0 + 3.0 * (i as f64 / n as f64)).collect(), coupling }
        }

        fn links(&self, i: usize) -> impl Iterator<Item = usize> + use<> {
            let n = self.weight.len();
            [i.wrapping_sub(1), i + 1].into_iter().filter(move |&j| j < n)
        }

        fn diagonal(&self, i: usize) -> f64 {
            1.0 + self.coupling * self.links(i).count() as f64 / self.weight[i]
        }
    }

    impl Operator for Chain {
        type Element = f64;
        fn apply(&self, x: &[f64], out: &mut [f64]) {
            out.par_iter_mut().enumerate().for_each(|(i, o)| {
                *o = x[i] + self.coupling / self.weight[i] * self.links(i).map(|j| x[i] - x[j]).sum::<f64>();
            });
        }
        fn precondition(&self, i: usize, residual: f64) -> f64 {
            residual / self.diagonal(i)
        }
        fn weight(&self, i: usize) -> f64 {
            self.weight[i]
        }
    }

    /// The same chain on 3-vectors in single precision.
    struct VectorChain(Chain);

    impl Operator for VectorChain {
        type Element = Vec3;
        fn apply(&self, x: &[Vec3], out: &mut [Vec3]) {
            let chain = &self.0;
            out.par_iter_mut().enumerate().for_each(|(i, o)| {
                *o = x[i] + (chain.coupling / chain.weight[i]) as f32 * chain.links(i).map(|j| x[i] - x[j]).sum::<Vec3>();
            });
        }
        fn precondition(&self, i: usize, residual: Vec3) -> Vec3 {
            residual / self.0.diagonal(i) as f32
        }
        fn weight(&self, i: usize) -> f64 {
            self.0.weight[i]
        }
    }

    /// Solves A x = A x_exact from x = 0.
    fn solve_for<O: Operator>(operator: &O, exact: &[O::Element], stop: Stop) -> (Vec<O::Element>, SolveReport) {
        let n = exact.len();
        let mut vectors = Vectors::default();
        vectors.resize(n);
        operator.apply(exact, &mut vectors.residual);
        let mut solution = vec![O::Element::ZERO; n];
        let report = solve(operator, stop, &mut solution, &mut vectors);
        (solution, report)
    }

    #[test]
    fn solves_a_weighted_scalar_chain_to_its_tolerance() {
        let chain = Chain::new(50.0);
        let exact: Vec<f64> = (0..chain.weight.len()).map(|i| (i as f64 * 0.01).sin() + 0.5).collect();
        let (solution, report) = solve_for(&chain, &exact, Stop { tolerance: 1e-10, max_iterations: 2000, rhs_norm: None });
        assert!(report.relative_residual <= 1e-10, "{report:?}");
        assert!(report.iterations > 1, "{report:?}");
        // A is self-adjoint in the weighted product with eigenvalues in [1, 1 + 4k/min w] =
        // [1, 201], so the relative error is at most 201 times the true relative residual.
        let error: Vec<f64> = solution.iter().zip(&exact).map(|(x, e)| x - e).collect();
        let relative_error = (inner(&chain, &error, &error) / inner(&chain, &exact, &exact)).sqrt();
        assert!(relative_error <= 201.0 * report.relative_residual, "relative error {relative_error:e}, {report:?}");
    }

    #[test]
    fn solves_a_weighted_vector_chain_in_single_precision() {
        let chain = VectorChain(Chain::new(20.0));
        let exact: Vec<Vec3> = (0..chain.0.weight.len()).map(|i| Vec3::new((i as f32 * 0.01).sin(), (i as f32 * 0.003).cos(), 1.0)).collect();
        let (solution, report) = solve_for(&chain, &exact, Stop { tolerance: 1e-5, max_iterations: 500, rhs_norm: None });
        assert!(report.relative_residual <= 1e-5, "{report:?}");
        // Eigenvalues in [1, 1 + 4 · 20] = [1, 81]: the relative error is at most 81 times the
        // relative residual, here the tolerance (the recurrence's residual carries f32 round-off).
        let error: Vec<Vec3> = solution.iter().zip(&exact).map(|(x, e)| *x - *e).collect();
        let relative_error = (inner(&chain, &error, &error) / inner(&chain, &exact, &exact)).sqrt();
        assert!(relative_error <= 81.0 * 1e-5, "relative error {relative_error:e}, {report:?}");
    }

    /// A diagonal system with three distinct entries, unpreconditioned, with varying weights.
    struct ThreeEigenvalues {
        weight: Vec<f64>,
    }

    impl ThreeEigenvalues {
        fn entry(i: usize) -> f64 {
            [1.0, 2.0, 5.0][i % 3]
        }
    }

    impl Operator for ThreeEigenvalues {
        type Element = f64;
        fn apply(&self, x: &[f64], out: &mut [f64]) {
            out.par_iter_mut().enumerate().for_each(|(i, o)| *o = Self::entry(i) * x[i]);
        }
        fn precondition(&self, _: usize, residual: f64) -> f64 {
            residual
        }
        fn weight(&self, i: usize) -> f64 {
            self.weight[i]
        }
    }

    /// CG's defining property (Saad 2003, §6.11): in exact arithmetic it ends after as many
    /// iterations as the operator has distinct eigenvalues; a steepest descent or a wrong β
    /// only converges geometrically.
    #[test]
    fn converges_in_as_many_iterations_as_distinct_eigenvalues() {
        let n = 2 * CHUNK + 1000;
        let system = ThreeEigenvalues { weight: (0..n).map(|i| 1.0 + (i % 7) as f64).collect() };
        let exact: Vec<f64> = (0..n).map(|i| (i as f64 * 0.013).cos()).collect();
        let (solution, report) = solve_for(&system, &exact, Stop { tolerance: 1e-12, max_iterations: 50, rhs_norm: None });
        assert_eq!(report.iterations, 3, "{report:?}");
        assert!(report.relative_residual <= 1e-12, "{report:?}");
        assert!(solution.iter().zip(&exact).all(|(x, e)| (x - e).abs() <= 1e-12), "the solution differs from x_exact");
    }

    #[test]
    fn a_zero_right_hand_side_takes_no_iteration() {
        let chain = Chain::new(1.0);
        let (solution, report) = solve_for(&chain, &vec![0.0; chain.weight.len()], Stop { tolerance: 1e-10, max_iterations: 10, rhs_norm: None });
        assert_eq!(report, SolveReport { iterations: 0, relative_residual: 0.0 });
        assert!(solution.iter().all(|&x| x == 0.0));
    }

    #[test]
    fn the_fused_pass_gives_the_bits_of_separate_passes() {
        let chain = Chain::new(50.0);
        let n = chain.weight.len();
        // Terms of very different sizes, so that the sums depend on the order they are added in.
        let values = |seed: f64| (0..n).map(|i| ((i as f64 + seed) * 0.37).sin() * 10f64.powi((i * 7 % 5) as i32 - 2)).collect::<Vec<f64>>();
        let (direction, product) = (values(1.0), values(2.0));
        let (mut solution, mut residual, mut preconditioned) = (values(3.0), values(4.0), vec![0.0; n]);
        let alpha = 0.731;
        let (rz, rr) = update(&chain, alpha, &direction, &product, &mut solution, &mut residual, &mut preconditioned);
        let separate: Vec<f64> = values(4.0).iter().zip(&product).map(|(r, p)| r - alpha * p).collect();
        assert_eq!(residual, separate);
        assert!(preconditioned.iter().enumerate().all(|(i, &z)| z == residual[i] / chain.diagonal(i)));
        assert_eq!(rz.to_bits(), inner(&chain, &residual, &preconditioned).to_bits());
        assert_eq!(rr.to_bits(), inner(&chain, &residual, &residual).to_bits());
    }
}
