//! The scalar functions OpenSim uses to map a coordinate onto a joint axis
//! (CustomJoint `TransformAxis`) or one coordinate onto another
//! (`CoordinateCouplerConstraint`).
//!
//! Each function is evaluated exactly as OpenSim 4.6 evaluates it, including the
//! behaviour outside the data range, because knee kinematics (SimmSpline) and
//! scaled models (MultiplierFunction) are evaluated at every frame and any
//! deviation moves markers by millimetres:
//!
//! * `SimmSpline`: the SIMM cubic spline (Forsythe–Malcolm–Moler end conditions,
//!   third derivatives at the ends from divided differences), linear
//!   extrapolation with the end slopes outside `[x0, xn]`.
//! * `NaturalCubicSpline`: OpenSim 4.6 loads this element *as a SimmSpline*
//!   (observed: `getConcreteClassName()` is SimmSpline and the values are the
//!   SIMM spline's), so odah reads it as [`Function::SimmSpline`] too.
//! * `GCVSpline`: Woltring's natural interpolating spline of odd degree
//!   `2m-1` (default 5). Only `error_variance = 0` (pure interpolation, what
//!   models store) is supported; smoothing fits are rejected when read.
//! * `PiecewiseLinearFunction`, `PiecewiseConstantFunction`, `LinearFunction`,
//!   `Constant`, `PolynomialFunction` (coefficients from highest degree down,
//!   as SimTK::Function::Polynomial), `MultiplierFunction` (scale × inner).

/// A one-argument function as stored in an .osim file. The variant keeps the
/// file's own parameters (so a model writes back unchanged); spline
/// coefficients are derived and cached in [`Spline`].
#[derive(Debug, Clone, PartialEq)]
pub enum Function {
    /// `Constant`: the value, whatever the argument.
    Constant(f64),
    /// `LinearFunction`: `slope * x + intercept` (`<coefficients>slope intercept`).
    Linear {
        /// First coefficient.
        slope: f64,
        /// Second coefficient.
        intercept: f64,
    },
    /// `SimmSpline`.
    SimmSpline(Spline),
    /// `GCVSpline` with `error_variance` 0 (interpolating).
    GcvSpline(GcvSpline),
    /// `PiecewiseLinearFunction`.
    PiecewiseLinear(Spline),
    /// `PiecewiseConstantFunction`.
    PiecewiseConstant {
        /// Abscissae, strictly increasing.
        x: Vec<f64>,
        /// Ordinates.
        y: Vec<f64>,
    },
    /// `MultiplierFunction`: `scale * inner(x)`. Scaling wraps translation
    /// functions in this.
    Multiplier {
        /// The scale factor.
        scale: f64,
        /// The wrapped function.
        inner: Box<Function>,
    },
    /// `PolynomialFunction`: `coefficients[0] x^(n-1) + ... + coefficients[n-1]`.
    Polynomial(Vec<f64>),
}

/// Knots and cached cubic coefficients: on `[x[i], x[i+1]]` the value is
/// `y[i] + dx*(b[i] + dx*(c[i] + dx*d[i]))`. Equality compares the knots only,
/// because the coefficients are a pure function of them.
#[derive(Debug, Clone)]
pub struct Spline {
    /// Abscissae (strictly increasing).
    pub x: Vec<f64>,
    /// Ordinates.
    pub y: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    d: Vec<f64>,
}

impl PartialEq for Spline {
    fn eq(&self, o: &Self) -> bool {
        self.x == o.x && self.y == o.y
    }
}

const TINY_NUMBER: f64 = 1e-7;

/// SIMM's binary search for the interval k with x[k] <= t <= x[k+1], for t
/// strictly inside the range. Exactly on an inner knot it may return the left
/// or the right interval depending on the search path — OpenSim does the
/// same, which shows in the derivative of a PiecewiseLinearFunction and the
/// value of a PiecewiseConstantFunction at a knot, so it is reproduced.
pub(crate) fn simm_interval(x: &[f64], t: f64) -> usize {
    let n = x.len();
    if n < 3 {
        return 0;
    }
    let (mut i, mut j) = (0usize, n);
    // Terminates: each step strictly shrinks [i, j]; bounded for safety with NaN.
    for _ in 0..2 * usize::BITS {
        let k = (i + j) / 2;
        if k + 1 >= n {
            return n - 2;
        }
        if t < x[k] {
            j = k;
        } else if t > x[k + 1] {
            i = k;
        } else {
            return k;
        }
    }
    0
}
const ROUNDOFF_ERROR: f64 = 2e-13;

/// Checks knots so that evaluation can never index out of bounds or divide by
/// zero: why a spline is rejected is told to the user instead.
fn check_knots(x: &[f64], y: &[f64], min: usize) -> Result<(), String> {
    if x.len() != y.len() {
        return Err(format!(
            "x has {} values but y has {}; expected the same number",
            x.len(),
            y.len()
        ));
    }
    if x.len() < min {
        return Err(format!("{} data points; at least {min} are required", x.len()));
    }
    if x.iter().chain(y.iter()).any(|v| !v.is_finite()) {
        return Err("non-finite x or y value".into());
    }
    if x.windows(2).any(|w| w[1] <= w[0]) {
        return Err("x values are not strictly increasing".into());
    }
    Ok(())
}

impl Spline {
    /// The SIMM spline (OpenSim `SimmSpline::calcCoefficients`).
    pub fn simm(x: Vec<f64>, y: Vec<f64>) -> Result<Spline, String> {
        check_knots(&x, &y, 2)?;
        let n = x.len();
        let (mut b, mut c, mut d) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        if n == 2 {
            let t = (x[1] - x[0]).max(TINY_NUMBER);
            b[0] = (y[1] - y[0]) / t;
            b[1] = b[0];
            return Ok(Spline { x, y, b, c, d });
        }
        let nm1 = n - 1;
        let nm2 = n - 2;
        d[0] = (x[1] - x[0]).max(TINY_NUMBER);
        c[1] = (y[1] - y[0]) / d[0];
        for i in 1..nm1 {
            d[i] = (x[i + 1] - x[i]).max(TINY_NUMBER);
            b[i] = 2.0 * (d[i - 1] + d[i]);
            c[i + 1] = (y[i + 1] - y[i]) / d[i];
            c[i] = c[i + 1] - c[i];
        }
        b[0] = -d[0];
        b[nm1] = -d[nm2];
        c[0] = 0.0;
        c[nm1] = 0.0;
        if n > 3 {
            let d31 = (x[3] - x[1]).max(TINY_NUMBER);
            let d20 = (x[2] - x[0]).max(TINY_NUMBER);
            let d1 = (x[nm1] - x[n - 3]).max(TINY_NUMBER);
            let d2 = (x[nm2] - x[n - 4]).max(TINY_NUMBER);
            let d30 = (x[3] - x[0]).max(TINY_NUMBER);
            let d3 = (x[nm1] - x[n - 4]).max(TINY_NUMBER);
            c[0] = c[2] / d31 - c[1] / d20;
            c[nm1] = c[nm2] / d1 - c[n - 3] / d2;
            c[0] = c[0] * d[0] * d[0] / d30;
            c[nm1] = -c[nm1] * d[nm2] * d[nm2] / d3;
        }
        for i in 1..n {
            let t = d[i - 1] / b[i - 1];
            b[i] -= t * d[i - 1];
            c[i] -= t * c[i - 1];
        }
        c[nm1] /= b[nm1];
        for j in 0..nm1 {
            let i = nm2 - j;
            c[i] = (c[i] - d[i] * c[i + 1]) / b[i];
        }
        b[nm1] = (y[nm1] - y[nm2]) / d[nm2] + d[nm2] * (c[nm2] + 2.0 * c[nm1]);
        for i in 0..nm1 {
            b[i] = (y[i + 1] - y[i]) / d[i] - d[i] * (c[i + 1] + 2.0 * c[i]);
            d[i] = (c[i + 1] - c[i]) / d[i];
            c[i] *= 3.0;
        }
        c[nm1] *= 3.0;
        d[nm1] = d[nm2];
        Ok(Spline { x, y, b, c, d })
    }

    /// Piecewise linear interpolation; the end segments' slopes extrapolate.
    pub fn linear(x: Vec<f64>, y: Vec<f64>) -> Result<Spline, String> {
        check_knots(&x, &y, 2)?;
        let n = x.len();
        let mut b = vec![0.0; n];
        for i in 0..n - 1 {
            b[i] = (y[i + 1] - y[i]) / (x[i + 1] - x[i]);
        }
        b[n - 1] = b[n - 2];
        Ok(Spline {
            x,
            y,
            b,
            c: vec![0.0; n],
            d: vec![0.0; n],
        })
    }

    /// The cached cubic coefficients `(b, c, d)` (see [`Spline`]), so that a
    /// device mirror evaluates exactly the polynomial pieces this type does.
    pub fn coefficients(&self) -> (&[f64], &[f64], &[f64]) {
        (&self.b, &self.c, &self.d)
    }

    fn interval(&self, t: f64) -> usize {
        simm_interval(&self.x, t)
    }

    /// Value and first derivative, with OpenSim's end handling.
    fn eval(&self, t: f64) -> (f64, f64) {
        let n = self.x.len();
        let (x, y, b, c, d) = (&self.x, &self.y, &self.b, &self.c, &self.d);
        if t < x[0] {
            return (y[0] + (t - x[0]) * b[0], b[0]);
        }
        if t > x[n - 1] {
            return (y[n - 1] + (t - x[n - 1]) * b[n - 1], b[n - 1]);
        }
        if (t - x[0]).abs() <= ROUNDOFF_ERROR {
            return (y[0], b[0]);
        }
        if (t - x[n - 1]).abs() <= ROUNDOFF_ERROR {
            return (y[n - 1], b[n - 1]);
        }
        let k = self.interval(t);
        let dx = t - x[k];
        (
            y[k] + dx * (b[k] + dx * (c[k] + dx * d[k])),
            b[k] + dx * (2.0 * c[k] + 3.0 * dx * d[k]),
        )
    }
}

/// Natural interpolating spline of degree `2m-1` as GCVSPL computes with zero
/// error variance, represented as
/// `s(t) = Σ_j a_j u^j + Σ_i w_i |u - u_i|^(2m-1)` with `Σ_i w_i u_i^k = 0`
/// (k < m), `u = (t - centre) / scale`. That is the unique natural spline
/// through the data; outside the data it continues as a polynomial of degree
/// `m-1`, as GCVSPL's natural boundary conditions require.
#[derive(Debug, Clone)]
pub struct GcvSpline {
    /// Half order m (degree 2m-1); 3 for the default degree 5.
    pub half_order: usize,
    /// Abscissae.
    pub x: Vec<f64>,
    /// Ordinates.
    pub y: Vec<f64>,
    centre: f64,
    scale: f64,
    poly: Vec<f64>,
    w: Vec<f64>,
}

impl PartialEq for GcvSpline {
    fn eq(&self, o: &Self) -> bool {
        self.half_order == o.half_order && self.x == o.x && self.y == o.y
    }
}

impl GcvSpline {
    /// Fits the interpolating natural spline; `degree` must be odd 1..=7.
    pub fn new(degree: usize, x: Vec<f64>, y: Vec<f64>) -> Result<GcvSpline, String> {
        if degree.is_multiple_of(2) || !(1..=7).contains(&degree) {
            return Err(format!("degree {degree}; expected 1, 3, 5 or 7"));
        }
        let m = degree.div_ceil(2);
        check_knots(&x, &y, 2 * m)?;
        let n = x.len();
        let centre = 0.5 * (x[0] + x[n - 1]);
        let scale = 0.5 * (x[n - 1] - x[0]);
        let u: Vec<f64> = x.iter().map(|v| (v - centre) / scale).collect();
        let p = 2 * m - 1;
        let dim = n + m;
        let mut a = vec![0.0; dim * dim];
        let mut rhs = vec![0.0; dim];
        for i in 0..n {
            for j in 0..n {
                a[i * dim + j] = (u[i] - u[j]).abs().powi(p as i32);
            }
            for k in 0..m {
                a[i * dim + n + k] = u[i].powi(k as i32);
                a[(n + k) * dim + i] = u[i].powi(k as i32);
            }
            rhs[i] = y[i];
        }
        let sol = solve_dense(&mut a, &mut rhs, dim).ok_or_else(|| "spline system is singular".to_string())?;
        Ok(GcvSpline {
            half_order: m,
            x,
            y,
            centre,
            scale,
            w: sol[..n].to_vec(),
            poly: sol[n..].to_vec(),
        })
    }

    /// The fitted representation `(centre, scale, polynomial coefficients a_j
    /// (lowest degree first), knot weights w_i)` of the type documentation, so
    /// that a device mirror can expand it into its exact polynomial pieces.
    pub fn natural_form(&self) -> (f64, f64, &[f64], &[f64]) {
        (self.centre, self.scale, &self.poly, &self.w)
    }

    fn eval(&self, t: f64) -> (f64, f64) {
        let u = (t - self.centre) / self.scale;
        let p = (2 * self.half_order - 1) as i32;
        let mut v = 0.0;
        let mut dv = 0.0;
        for (k, a) in self.poly.iter().enumerate() {
            v += a * u.powi(k as i32);
            if k > 0 {
                dv += a * k as f64 * u.powi(k as i32 - 1);
            }
        }
        for (xi, wi) in self.x.iter().zip(&self.w) {
            let ui = (xi - self.centre) / self.scale;
            let r = u - ui;
            v += wi * r.abs().powi(p);
            dv += wi * p as f64 * r.abs().powi(p - 1) * r.signum();
        }
        (v, dv / self.scale)
    }
}

/// Gaussian elimination with partial pivoting; `None` if singular.
fn solve_dense(a: &mut [f64], b: &mut [f64], n: usize) -> Option<Vec<f64>> {
    for col in 0..n {
        let piv = (col..n).max_by(|&i, &j| {
            a[i * n + col]
                .abs()
                .partial_cmp(&a[j * n + col].abs())
                .unwrap_or(std::cmp::Ordering::Equal)
        })?;
        if a[piv * n + col].abs() < 1e-300 || !a[piv * n + col].is_finite() {
            return None;
        }
        if piv != col {
            for k in 0..n {
                a.swap(piv * n + k, col * n + k);
            }
            b.swap(piv, col);
        }
        for r in col + 1..n {
            let f = a[r * n + col] / a[col * n + col];
            if f != 0.0 {
                for k in col..n {
                    a[r * n + k] -= f * a[col * n + k];
                }
                b[r] -= f * b[col];
            }
        }
    }
    let mut x = vec![0.0; n];
    for r in (0..n).rev() {
        let mut s = b[r];
        for k in r + 1..n {
            s -= a[r * n + k] * x[k];
        }
        x[r] = s / a[r * n + r];
    }
    Some(x)
}

impl Function {
    /// The OpenSim XML element name, for messages and the writer.
    pub fn type_name(&self) -> &'static str {
        match self {
            Function::Constant(_) => "Constant",
            Function::Linear { .. } => "LinearFunction",
            Function::SimmSpline(_) => "SimmSpline",
            Function::GcvSpline(_) => "GCVSpline",
            Function::PiecewiseLinear(_) => "PiecewiseLinearFunction",
            Function::PiecewiseConstant { .. } => "PiecewiseConstantFunction",
            Function::Multiplier { .. } => "MultiplierFunction",
            Function::Polynomial(_) => "PolynomialFunction",
        }
    }

    /// True when the value does not depend on the argument, so a transform
    /// axis without coordinate may use it.
    pub fn is_constant(&self) -> bool {
        match self {
            Function::Constant(_) => true,
            Function::Multiplier { inner, .. } => inner.is_constant(),
            Function::Polynomial(c) => c.len() <= 1,
            _ => false,
        }
    }

    /// Value at `x`.
    pub fn value(&self, x: f64) -> f64 {
        self.value_and_derivative(x).0
    }

    /// Value and first derivative at `x` (the FK Jacobian needs both).
    pub fn value_and_derivative(&self, x: f64) -> (f64, f64) {
        match self {
            Function::Constant(v) => (*v, 0.0),
            Function::Linear { slope, intercept } => (slope * x + intercept, *slope),
            Function::SimmSpline(s) => s.eval(x),
            Function::PiecewiseLinear(s) => s.eval(x),
            Function::GcvSpline(g) => g.eval(x),
            Function::PiecewiseConstant { x: xs, y } => (piecewise_constant(xs, y, x), 0.0),
            Function::Multiplier { scale, inner } => {
                let (v, d) = inner.value_and_derivative(x);
                (scale * v, scale * d)
            }
            Function::Polynomial(c) => {
                let mut v = 0.0;
                let mut d = 0.0;
                for &a in c {
                    d = d * x + v;
                    v = v * x + a;
                }
                (v, d)
            }
        }
    }
}

/// OpenSim `PiecewiseConstantFunction` as observed in 4.6: the first y below
/// the range, the last y from the last knot on, otherwise y of the interval's
/// left knot (interval from the SIMM search, see [`simm_interval`]).
fn piecewise_constant(xs: &[f64], y: &[f64], x: f64) -> f64 {
    let n = xs.len();
    if n == 0 || x.is_nan() {
        return f64::NAN;
    }
    if x <= xs[0] + ROUNDOFF_ERROR || n == 1 {
        return y[0];
    }
    if x >= xs[n - 1] - ROUNDOFF_ERROR {
        return y[n - 1];
    }
    y[simm_interval(xs, x)]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fd(f: &Function, x: f64) -> f64 {
        let h = 1e-6;
        (f.value(x + h) - f.value(x - h)) / (2.0 * h)
    }

    #[test]
    fn splines_interpolate_their_knots() {
        let x = vec![0.0, 0.3, 0.7, 1.2, 1.5, 2.1];
        let y = vec![0.1, -0.2, 0.4, 0.45, 0.0, 0.3];
        let fs = [
            Function::SimmSpline(Spline::simm(x.clone(), y.clone()).unwrap()),
            Function::PiecewiseLinear(Spline::linear(x.clone(), y.clone()).unwrap()),
            Function::GcvSpline(GcvSpline::new(5, x.clone(), y.clone()).unwrap()),
            Function::GcvSpline(GcvSpline::new(3, x.clone(), y.clone()).unwrap()),
        ];
        for f in &fs {
            for (xi, yi) in x.iter().zip(&y) {
                assert!((f.value(*xi) - yi).abs() < 1e-9, "{} at {xi}", f.type_name());
            }
        }
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let x = vec![0.0, 0.3, 0.7, 1.2, 1.5, 2.1];
        let y = vec![0.1, -0.2, 0.4, 0.45, 0.0, 0.3];
        let fs = [
            Function::SimmSpline(Spline::simm(x.clone(), y.clone()).unwrap()),
            Function::GcvSpline(GcvSpline::new(5, x.clone(), y.clone()).unwrap()),
            Function::Multiplier {
                scale: 1.7,
                inner: Box::new(Function::SimmSpline(Spline::simm(x.clone(), y.clone()).unwrap())),
            },
            Function::Polynomial(vec![0.5, -1.0, 2.0, 0.25]),
            Function::Linear {
                slope: -2.0,
                intercept: 0.5,
            },
        ];
        for f in &fs {
            for &t in &[-0.5, 0.1, 0.5, 1.0, 1.33, 1.9, 2.5] {
                let (_, d) = f.value_and_derivative(t);
                assert!(
                    (d - fd(f, t)).abs() < 1e-6,
                    "{} at {t}: {d} vs {}",
                    f.type_name(),
                    fd(f, t)
                );
            }
        }
    }

    #[test]
    fn knot_interval_follows_simm_search() {
        let x = [-1.0, -0.6, -0.2, 0.1, 0.5, 0.8, 1.0];
        // OpenSim picks the right interval at -0.6 and the left one at 0.5.
        assert_eq!(simm_interval(&x, -0.6), 1);
        assert_eq!(simm_interval(&x, 0.5), 3);
        assert_eq!(simm_interval(&x, 0.95), 5);
        // NaN stops the search at the first midpoint, a valid index, as in OpenSim.
        assert_eq!(simm_interval(&x, f64::NAN), 3);
    }

    #[test]
    fn polynomial_is_highest_degree_first() {
        let f = Function::Polynomial(vec![2.0, 0.0, 1.0]);
        assert_eq!(f.value(3.0), 19.0);
    }

    #[test]
    fn bad_knots_are_rejected() {
        assert!(Spline::simm(vec![0.0, 0.0, 1.0], vec![1.0, 2.0, 3.0]).is_err());
        assert!(Spline::simm(vec![0.0], vec![1.0]).is_err());
        assert!(Spline::linear(vec![0.0, 1.0], vec![1.0]).is_err());
        assert!(GcvSpline::new(5, vec![0.0, 1.0, 2.0], vec![0.0; 3]).is_err());
        assert!(GcvSpline::new(4, vec![0.0; 8], vec![0.0; 8]).is_err());
    }
}
