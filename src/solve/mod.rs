//! Bounded damped least squares (Levenberg–Marquardt with an active set),
//! shared by inverse kinematics and marker placement.
//!
//! The solver never sees residuals or Jacobians directly: it works on the
//! normal equations `JᵀJ`, `Jᵀr` and the cost `Σ r²` ([`NormalEquations`]),
//! because that is what a batched device pass can reduce per frame cheaply
//! (n×n + n numbers instead of m×n). A CPU problem builds them from its
//! residuals with [`NormalEquations::from_residuals`]; a GPU path fills them
//! for a batch of frames and drives one [`LmState`] per frame:
//!
//! ```text
//! loop {
//!     ne[f]   = normal equations at state[f].x        (device, batch)
//!     cand[f] = state[f].propose(&ne[f], bounds)      (CPU, damped solve)
//!     cost[f] = cost at cand[f]                       (device, batch)
//!     state[f].update(cand[f], cost[f])               (CPU, accept/reject)
//! }
//! ```
//!
//! Bounds are handled as a projected Gauss–Newton method: a parameter at a
//! bound whose gradient pushes it outwards is held for the step, the others
//! take the damped step, and the result is clipped to the box. A step is
//! accepted only if the true cost decreases, so the cost never increases
//! across accepted steps.

use crate::{Error, Result};

/// `JᵀJ` (row-major n×n), `Jᵀr` and the cost `Σ r²` at one point.
#[derive(Debug, Clone, PartialEq)]
pub struct NormalEquations {
    /// Number of parameters.
    pub n: usize,
    /// `JᵀJ`, row-major.
    pub jtj: Vec<f64>,
    /// `Jᵀr` (half the gradient of the cost).
    pub jtr: Vec<f64>,
    /// `Σ r²`.
    pub cost: f64,
}

impl NormalEquations {
    /// Zeroed equations for `n` parameters, for accumulating row by row.
    pub fn zeros(n: usize) -> NormalEquations {
        NormalEquations {
            n,
            jtj: vec![0.0; n * n],
            jtr: vec![0.0; n],
            cost: 0.0,
        }
    }

    /// Builds the equations from residuals `r` (m) and a row-major Jacobian
    /// `j` (m×n), so CPU problems need not form them by hand.
    pub fn from_residuals(r: &[f64], j: &[f64], n: usize) -> NormalEquations {
        let mut ne = NormalEquations::zeros(n);
        for (i, &ri) in r.iter().enumerate() {
            ne.add_row(&j[i * n..(i + 1) * n], ri);
        }
        ne
    }

    /// Adds one residual row `ri` with Jacobian row `row`.
    pub fn add_row(&mut self, row: &[f64], ri: f64) {
        let n = self.n;
        self.cost += ri * ri;
        for a in 0..n {
            let ja = row[a];
            if ja == 0.0 {
                continue;
            }
            self.jtr[a] += ja * ri;
            let dst = &mut self.jtj[a * n + a..(a + 1) * n];
            for (d, &jb) in dst.iter_mut().zip(&row[a..n]) {
                *d += ja * jb;
            }
        }
    }

    /// [`NormalEquations::add_row`] for a row whose only non-zero entries are
    /// at `idx` (ascending): the same sums in the same order, without the
    /// zero products.
    pub fn add_sparse_row(&mut self, idx: &[usize], row: &[f64], ri: f64) {
        let n = self.n;
        self.cost += ri * ri;
        for (k, &a) in idx.iter().enumerate() {
            let ja = row[a];
            if ja == 0.0 {
                continue;
            }
            self.jtr[a] += ja * ri;
            let dst = &mut self.jtj[a * n..(a + 1) * n];
            for &b in &idx[k..] {
                dst[b] += ja * row[b];
            }
        }
    }

    /// Copies the upper triangle to the lower one (rows are accumulated into
    /// the upper triangle only).
    pub fn symmetrize(&mut self) {
        let n = self.n;
        for a in 0..n {
            for b in 0..a {
                self.jtj[a * n + b] = self.jtj[b * n + a];
            }
        }
    }
}

/// A least-squares problem the CPU can evaluate: the cost alone (for step
/// acceptance) and the normal equations (for the step).
pub trait NormalSource {
    /// Number of parameters.
    fn n_params(&self) -> usize;
    /// `Σ r²` at `x`.
    fn cost(&mut self, x: &[f64]) -> Result<f64>;
    /// Normal equations at `x`.
    fn normal_equations(&mut self, x: &[f64]) -> Result<NormalEquations>;
}

/// Box constraints; `±∞` where a parameter is free.
#[derive(Debug, Clone, PartialEq)]
pub struct Bounds {
    /// Lower bounds.
    pub lo: Vec<f64>,
    /// Upper bounds.
    pub hi: Vec<f64>,
}

impl Bounds {
    /// No bounds on `n` parameters.
    pub fn unbounded(n: usize) -> Bounds {
        Bounds {
            lo: vec![f64::NEG_INFINITY; n],
            hi: vec![f64::INFINITY; n],
        }
    }

    /// Clips `x` into the box. NaN stays NaN, for the caller to reject:
    /// `f64::max` would turn it into the bound, a finite point nothing
    /// computed.
    pub fn project(&self, x: &mut [f64]) {
        for (i, v) in x.iter_mut().enumerate() {
            if !v.is_nan() {
                *v = v.max(self.lo[i]).min(self.hi[i]);
            }
        }
    }
}

/// Stopping rules. The defaults converge far below OpenSim's 1e-8 accuracy
/// setting, because the angles are ground truth. On the Rajagopal walking
/// trial they end within 3.3e-5° of a solve to 1e-15 relative cost and
/// 1e-11 steps, at 6.9 proposals per frame instead of 13.6. The tighter
/// solve only repeats steps that rounding rejects.
#[derive(Debug, Clone, PartialEq)]
pub struct LmSettings {
    /// Give up after this many proposals (accepted or not).
    pub max_iterations: usize,
    /// Initial damping relative to the diagonal of `JᵀJ`.
    pub initial_lambda: f64,
    /// Stop when an accepted step moved every parameter by less than this.
    pub step_tolerance: f64,
    /// Stop when an accepted step lowered the cost by less than this
    /// fraction of it.
    pub cost_tolerance: f64,
    /// Stop when the projected gradient `|Jᵀr|∞` is below this.
    pub gradient_tolerance: f64,
    /// Largest change of any parameter in one proposal (radians or
    /// metres); a longer step is damped until it fits. Near a singular pose
    /// (a shoulder at 90° abduction, where flexion and axial rotation turn
    /// about one axis) an almost undamped step runs along the near-null
    /// combination by a half turn and lands in another minimum; a limit
    /// keeps a warm-started frame near its start. Infinite: no limit.
    pub max_step: f64,
}

impl Default for LmSettings {
    fn default() -> Self {
        LmSettings {
            max_iterations: 500,
            initial_lambda: 1e-3,
            step_tolerance: 1e-9,
            cost_tolerance: 1e-12,
            gradient_tolerance: 1e-14,
            max_step: f64::INFINITY,
        }
    }
}

/// Why a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Status {
    /// Still iterating.
    Running,
    /// A tolerance was met.
    Converged,
    /// `max_iterations` reached (the best point so far is kept).
    MaxIterations,
}

/// One frame's solver state, kept between a proposal and its verdict so
/// that many frames can be stepped in lock step (module documentation).
#[derive(Debug, Clone)]
pub struct LmState {
    /// Current (best accepted) parameters.
    pub x: Vec<f64>,
    /// Cost at `x`.
    pub cost: f64,
    /// Damping factor.
    pub lambda: f64,
    nu: f64,
    /// Proposals made.
    pub iterations: usize,
    /// Accepted proposals.
    pub accepted: usize,
    /// Where the solve stands.
    pub status: Status,
    predicted: f64,
    settings: LmSettings,
}

/// Solves `a x = b` in place for symmetric positive definite `a` (n×n,
/// row-major); false when `a` is not positive definite.
pub fn cholesky_solve(a: &mut [f64], b: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if d <= 0.0 || !d.is_finite() {
            return false;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[i * n + k] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= a[k * n + i] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    true
}

impl LmState {
    /// Starts at `x0` (projected into `bounds`) whose cost is `cost0`.
    pub fn new(mut x0: Vec<f64>, cost0: f64, bounds: &Bounds, settings: &LmSettings) -> LmState {
        bounds.project(&mut x0);
        LmState {
            x: x0,
            cost: cost0,
            lambda: settings.initial_lambda,
            nu: 2.0,
            iterations: 0,
            accepted: 0,
            status: Status::Running,
            predicted: 0.0,
            settings: settings.clone(),
        }
    }

    /// A candidate point from the normal equations at `self.x`, or `None`
    /// when the solve has ended (then `status` says why). `self.cost` stays
    /// the value of the cost evaluation that accepted `self.x`, not the
    /// equations' own sum (which can differ in the last bits), so that
    /// acceptance always compares values of the same function.
    pub fn propose(&mut self, ne: &NormalEquations, bounds: &Bounds) -> Option<Vec<f64>> {
        if self.status != Status::Running {
            return None;
        }
        if self.iterations >= self.settings.max_iterations {
            self.status = Status::MaxIterations;
            return None;
        }
        let n = ne.n;
        // Active set: parameters at a bound pushed outwards by the descent
        // direction -g are held.
        let free: Vec<usize> = (0..n)
            .filter(|&i| {
                let g = ne.jtr[i];
                !((self.x[i] <= bounds.lo[i] && g > 0.0) || (self.x[i] >= bounds.hi[i] && g < 0.0))
            })
            .collect();
        let gmax = free.iter().map(|&i| ne.jtr[i].abs()).fold(0.0, f64::max);
        if free.is_empty() || gmax <= self.settings.gradient_tolerance {
            self.status = Status::Converged;
            return None;
        }
        let nf = free.len();
        let dmax = free.iter().map(|&i| ne.jtj[i * n + i]).fold(0.0, f64::max);
        let floor = 1e-9 * dmax.max(1e-300);
        loop {
            self.iterations += 1;
            let mut a = vec![0.0; nf * nf];
            let mut b = vec![0.0; nf];
            for (ra, &ia) in free.iter().enumerate() {
                for (rb, &ib) in free.iter().enumerate() {
                    a[ra * nf + rb] = ne.jtj[ia * n + ib];
                }
                a[ra * nf + ra] += self.lambda * ne.jtj[ia * n + ia].max(floor);
                b[ra] = -ne.jtr[ia];
            }
            let too_long = |b: &[f64]| b.iter().any(|v| v.abs() > self.settings.max_step);
            if cholesky_solve(&mut a, &mut b, nf) && !too_long(&b) {
                let mut cand = self.x.clone();
                for (ra, &ia) in free.iter().enumerate() {
                    cand[ia] += b[ra];
                }
                bounds.project(&mut cand);
                // Predicted decrease of the linear model for the projected step.
                let d: Vec<f64> = (0..n).map(|i| cand[i] - self.x[i]).collect();
                let mut lin = 0.0;
                let mut quad = 0.0;
                for i in 0..n {
                    if d[i] == 0.0 {
                        continue;
                    }
                    lin += ne.jtr[i] * d[i];
                    let row = &ne.jtj[i * n..(i + 1) * n];
                    quad += d[i] * row.iter().zip(&d).map(|(a, b)| a * b).sum::<f64>();
                }
                self.predicted = -(2.0 * lin + quad);
                if d.iter().all(|v| v.is_finite()) {
                    return Some(cand);
                }
            }
            // Not positive definite, a non-finite step or one longer than
            // max_step: damp harder.
            self.lambda *= self.nu;
            self.nu *= 2.0;
            if self.iterations >= self.settings.max_iterations || !self.lambda.is_finite() {
                self.status = Status::MaxIterations;
                return None;
            }
        }
    }

    /// Accepts `cand` if its cost is lower than the current one, adapts the
    /// damping, and checks the stopping rules. Returns whether it was
    /// accepted.
    pub fn update(&mut self, cand: Vec<f64>, cand_cost: f64) -> bool {
        let actual = self.cost - cand_cost;
        let ok = cand_cost.is_finite() && actual > 0.0;
        if ok {
            let rho = if self.predicted > 0.0 {
                actual / self.predicted
            } else {
                1.0
            };
            let step = cand.iter().zip(&self.x).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            let rel = actual / self.cost.max(f64::MIN_POSITIVE);
            self.x = cand;
            self.cost = cand_cost;
            self.accepted += 1;
            self.lambda *= (1.0 / 3.0f64).max(1.0 - (2.0 * rho - 1.0).powi(3));
            self.lambda = self.lambda.max(1e-12);
            self.nu = 2.0;
            if step <= self.settings.step_tolerance || rel <= self.settings.cost_tolerance {
                self.status = Status::Converged;
            }
        } else {
            // A step that cannot lower the cost even when tiny means we are at
            // the minimum to rounding.
            let step = cand.iter().zip(&self.x).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            if step <= self.settings.step_tolerance {
                self.status = Status::Converged;
            }
            self.lambda *= self.nu;
            self.nu *= 2.0;
            if !self.lambda.is_finite() || self.lambda > 1e30 {
                self.status = Status::Converged;
            }
        }
        ok
    }
}

/// What a CPU solve did.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveReport {
    /// The solution.
    pub x: Vec<f64>,
    /// Its cost `Σ r²`.
    pub cost: f64,
    /// Proposals made.
    pub iterations: usize,
    /// Proposals accepted.
    pub accepted: usize,
    /// How it ended.
    pub status: Status,
}

/// Minimises the problem's cost from `x0` within `bounds` on the CPU.
pub fn solve<P: NormalSource>(p: &mut P, x0: Vec<f64>, bounds: &Bounds, settings: &LmSettings) -> Result<SolveReport> {
    let n = p.n_params();
    if x0.len() != n || bounds.lo.len() != n || bounds.hi.len() != n {
        return Err(Error::Invalid(format!(
            "solver: {} start values and {}/{} bounds for {n} parameters",
            x0.len(),
            bounds.lo.len(),
            bounds.hi.len()
        )));
    }
    if x0.iter().any(|v| !v.is_finite()) {
        return Err(Error::Invalid("solver: start point is not finite".into()));
    }
    let mut x0 = x0;
    bounds.project(&mut x0);
    let c0 = p.cost(&x0)?;
    let mut st = LmState::new(x0, c0, bounds, settings);
    loop {
        let ne = p.normal_equations(&st.x)?;
        let Some(cand) = st.propose(&ne, bounds) else { break };
        let c = p.cost(&cand)?;
        st.update(cand, c);
    }
    Ok(SolveReport {
        x: st.x,
        cost: st.cost,
        iterations: st.iterations,
        accepted: st.accepted,
        status: st.status,
    })
}

#[cfg(test)]
mod tests;
