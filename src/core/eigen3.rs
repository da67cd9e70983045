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
    let trace = a00 + a11 + a22;
    let minors = a00 * a11 - a01 * a01 + a00 * a22 - a02 * a02 + a11 * a22 - a12 * a12;
    let det = a00 * (a11 * a22 - a12 * a12) - a01 * (a01 * a22 - a12 * a02)
        + a02 * (a01 * a12 - a11 * a02);
    // minors = λ1λ2 + λ1λ3 + λ2λ3: tiny relative to trace² means at most one
    // direction of spread, i.e. collinear points.
    if !(trace > 0.0) || minors <= 1e-10 * trace * trace {
        return None;
    }
    let mut lambda = 0.0f64;
    for _ in 0..32 {
        let p = ((lambda - trace) * lambda + minors) * lambda - det;
        let dp = (3.0 * lambda - 2.0 * trace) * lambda + minors;
        if !(dp > 0.0) {
            break;
        }
        let step = -p / dp;
        lambda += step;
        if step.abs() <= 1e-13 * trace {
            break;
        }
    }
    // The eigenvector is orthogonal to the rows of (A - λI): take the best
    // conditioned cross product of two of them.
    let r0 = [a00 - lambda, a01, a02];
    let r1 = [a01, a11 - lambda, a12];
    let r2 = [a02, a12, a22 - lambda];
    let c01 = cross(r0, r1);
    let c02 = cross(r0, r2);
    let c12 = cross(r1, r2);
    let (n01, n02, n12) = (norm2(c01), norm2(c02), norm2(c12));
    let (v, n) = if n01 >= n02 && n01 >= n12 {
        (c01, n01)
    } else if n02 >= n12 {
        (c02, n02)
    } else {
        (c12, n12)
    };
    if !(n > 0.0) {
        return None;
    }
    let inv = 1.0 / n.sqrt();
    Some((lambda.max(0.0), [v[0] * inv, v[1] * inv, v[2] * inv]))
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
