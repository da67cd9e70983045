//! Closed-form plane fitting for 3x3 symmetric covariance matrices.
//!
//! The mapping baseline fits a plane to every cell's neighbourhood (tens of
//! thousands of fits per scan); an iterative eigen-solver costs about a
//! microsecond each, the closed form below (Smith 1961) a small fraction.

/// Smallest eigenvalue and its unit eigenvector of the symmetric positive
/// semi-definite matrix `[[a00, a01, a02], [a01, a11, a12], [a02, a12, a22]]`
/// (a covariance), or `None` when the two smallest eigenvalues vanish
/// together (points on a line or a single point), where the plane is
/// undefined.
///
/// The eigenvalue is the smallest root of the characteristic polynomial
/// `p(λ) = λ³ - tr λ² + m λ - det`. All roots are >= 0 and `p` is increasing
/// and concave left of the smallest one, so Newton's method started at 0
/// climbs to it monotonically, and for plane-like neighbourhoods (smallest
/// eigenvalue far below the others) converges in two or three steps.
pub fn smallest_eigenpair(
    a00: f64,
    a01: f64,
    a02: f64,
    a11: f64,
    a12: f64,
    a22: f64,
) -> Option<(f64, [f64; 3])> {
    let (lambda, v, ok, _) = kernel([a00, a01, a02, a11, a12, a22], MAX_NEWTON_STEPS);
    ok.then_some((lambda, v))
}

/// Newton steps of the vectorised pass; quadratic convergence makes 8 ample
/// for plane-like neighbourhoods, and a fixed count keeps it branch-free.
const NEWTON_STEPS: usize = 8;
/// Newton steps for the few matrices (nearly isotropic spreads) that the
/// vectorised pass leaves unconverged.
const MAX_NEWTON_STEPS: usize = 100;

/// Covariance matrices in structure-of-arrays form, `[a00, a01, a02, a11,
/// a12, a22]` per entry.
pub type Covariances = Vec<[f64; 6]>;

/// [`smallest_eigenpair`] over many matrices at once: for each, the smallest
/// eigenvalue, `|z|` of its unit eigenvector, and whether the plane is
/// defined. Branch-free, so it vectorises across matrices (AVX-512 where the
/// CPU has it).
pub fn smallest_eigen_batch(
    cov: &[[f64; 6]],
    lambda: &mut [f64],
    normal_z: &mut [f64],
    ok: &mut [bool],
) {
    crate::simd::with_avx512f(Batch(cov, lambda, normal_z, ok));
}

/// [`batch_portable`] as a [`crate::simd::Kernel`].
struct Batch<'a>(&'a [[f64; 6]], &'a mut [f64], &'a mut [f64], &'a mut [bool]);

impl crate::simd::Kernel for Batch<'_> {
    type Output = ();
    #[inline(always)]
    fn run(self) {
        batch_portable(self.0, self.1, self.2, self.3);
    }
}

#[inline(always)]
fn batch_portable(cov: &[[f64; 6]], lambda: &mut [f64], normal_z: &mut [f64], ok: &mut [bool]) {
    let n = cov.len();
    let (lambda, normal_z, ok) = (&mut lambda[..n], &mut normal_z[..n], &mut ok[..n]);
    let mut unconverged = vec![false; n];
    for i in 0..n {
        let (l, v, good, done) = kernel(cov[i], NEWTON_STEPS);
        lambda[i] = l;
        normal_z[i] = v[2].abs();
        ok[i] = good;
        unconverged[i] = !done;
    }
    for i in (0..n).filter(|&i| unconverged[i]) {
        let (l, v, good, _) = kernel(cov[i], MAX_NEWTON_STEPS);
        lambda[i] = l;
        normal_z[i] = v[2].abs();
        ok[i] = good;
    }
}

#[inline(always)]
/// Smallest eigenvalue, its unit eigenvector, whether the plane is defined,
/// and whether Newton's method converged within `steps`.
fn kernel(a: [f64; 6], steps: usize) -> (f64, [f64; 3], bool, bool) {
    let [a00, a01, a02, a11, a12, a22] = a;
    let trace = a00 + a11 + a22;
    let minors = a00 * a11 - a01 * a01 + a00 * a22 - a02 * a02 + a11 * a22 - a12 * a12;
    let det = a00 * (a11 * a22 - a12 * a12) - a01 * (a01 * a22 - a12 * a02)
        + a02 * (a01 * a12 - a11 * a02);
    // minors = λ1λ2 + λ1λ3 + λ2λ3: tiny relative to trace² means at most one
    // direction of spread, i.e. collinear points.
    let spread = trace > 0.0 && minors > 1e-10 * trace * trace;
    let mut lambda = 0.0f64;
    let mut step = 0.0f64;
    for _ in 0..steps {
        let p = ((lambda - trace) * lambda + minors) * lambda - det;
        let dp = (3.0 * lambda - 2.0 * trace) * lambda + minors;
        step = if dp > 0.0 { -p / dp } else { 0.0 };
        lambda += step;
    }
    // relative precision 1e-9 in λ: roughness (sqrt λ) to 5e-10
    let converged = step.abs() <= 1e-9 * lambda + 1e-15 * trace;
    // The eigenvector is orthogonal to the rows of (A - λI): take the best
    // conditioned cross product of two of them.
    let r0 = [a00 - lambda, a01, a02];
    let r1 = [a01, a11 - lambda, a12];
    let r2 = [a02, a12, a22 - lambda];
    let c01 = cross(r0, r1);
    let c02 = cross(r0, r2);
    let c12 = cross(r1, r2);
    let (n01, n02, n12) = (norm2(c01), norm2(c02), norm2(c12));
    let pick01 = n01 >= n02 && n01 >= n12;
    let pick02 = !pick01 && n02 >= n12;
    let sel = |k: usize| {
        if pick01 {
            c01[k]
        } else if pick02 {
            c02[k]
        } else {
            c12[k]
        }
    };
    let v = [sel(0), sel(1), sel(2)];
    let nn = if pick01 {
        n01
    } else if pick02 {
        n02
    } else {
        n12
    };
    let good = spread && nn > 0.0;
    let inv = if good { 1.0 / nn.sqrt() } else { 0.0 };
    (
        lambda.max(0.0),
        [v[0] * inv, v[1] * inv, v[2] * inv],
        good,
        converged,
    )
}

#[inline]
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[inline]
fn norm2(a: [f64; 3]) -> f64 {
    a[0] * a[0] + a[1] * a[1] + a[2] * a[2]
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, SymmetricEigen};

    #[test]
    fn agrees_with_nalgebra_on_random_matrices() {
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        for _ in 0..500 {
            let m = Matrix3::from_fn(|_, _| rnd());
            let a = m * m.transpose();
            let (l, v) = smallest_eigenpair(
                a[(0, 0)],
                a[(0, 1)],
                a[(0, 2)],
                a[(1, 1)],
                a[(1, 2)],
                a[(2, 2)],
            )
            .expect("random matrices are not degenerate");
            let e = SymmetricEigen::new(a);
            let k = e.eigenvalues.imin();
            assert!(
                (l - e.eigenvalues[k]).abs() < 1e-9,
                "{l} vs {}",
                e.eigenvalues[k]
            );
            let ev = e.eigenvectors.column(k);
            let dot = (v[0] * ev[0] + v[1] * ev[1] + v[2] * ev[2]).abs();
            assert!(dot > 1.0 - 1e-6, "eigenvectors differ: dot {dot}");
        }
    }

    #[test]
    fn collinear_points_have_no_plane() {
        // covariance of points along the x axis
        assert!(smallest_eigenpair(1.0, 0.0, 0.0, 0.0, 0.0, 0.0).is_none());
    }
}
