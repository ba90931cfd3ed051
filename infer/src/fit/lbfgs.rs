//! L-BFGS for one scan's codes (`optimizer = "lbfgs"`): a quasi-Newton method on a fixed
//! draw of the scan's points, where Adam takes noisy steps on a fresh draw each step.
//!
//! Written here rather than taken from a crate: the fit evaluates every scan of a group in
//! one batched forward and backward, so each scan's optimiser must hand out the point it wants
//! next and be told its loss and gradient there (ask and tell), which the Rust L-BFGS crates
//! (argmin, liblbfgs ports) do not offer without owning the loop; and the codes are a few
//! hundred numbers, so the two-loop recursion and a backtracking line search are short.
use std::collections::VecDeque;

/// Armijo's sufficient-decrease constant.
const ARMIJO: f64 = 1e-4;
/// Below this step the line search gives up on the direction and restarts from the gradient.
const MIN_STEP: f64 = 1e-6;

/// One scan's L-BFGS state.
#[derive(Debug, Clone)]
pub struct Lbfgs {
    /// The last accepted point, its loss and gradient (`None` before the first evaluation).
    accepted: Option<(Vec<f64>, f64, Vec<f64>)>,
    /// The point to evaluate next.
    trial: Vec<f64>,
    /// The search direction and the step along it that `trial` is at.
    direction: Vec<f64>,
    step: f64,
    /// (s, y) pairs, newest last.
    history: VecDeque<(Vec<f64>, Vec<f64>)>,
    memory: usize,
    /// The length of a step along the steepest direction, when there is no curvature yet.
    first_step: f64,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

impl Lbfgs {
    /// Starts at `x0`; `first_step` is the length of the first step (along -g), `memory` the
    /// number of curvature pairs kept.
    pub fn new(x0: Vec<f64>, first_step: f64, memory: usize) -> Self {
        Self {
            accepted: None,
            direction: vec![0.0; x0.len()],
            trial: x0,
            step: 0.0,
            history: VecDeque::new(),
            memory: memory.max(1),
            first_step,
        }
    }

    /// Where the loss and gradient are wanted next.
    pub fn point(&self) -> &[f64] {
        &self.trial
    }

    /// The best point so far and its loss (the start before any evaluation).
    pub fn best(&self) -> (&[f64], f64) {
        match &self.accepted {
            Some((x, f, _)) => (x, *f),
            None => (&self.trial, f64::NAN),
        }
    }

    /// The loss `f` and gradient `g` at [`Lbfgs::point`]; prepares the next point. True when
    /// the point was accepted (it is the new best).
    pub fn tell(&mut self, f: f64, g: &[f64]) -> bool {
        let accept = match &self.accepted {
            None => true,
            Some((_, f0, g0)) => {
                f.is_finite() && f <= f0 + ARMIJO * self.step * dot(g0, &self.direction)
            }
        };
        if accept {
            if let Some((x0, _, g0)) = self.accepted.take() {
                let s: Vec<f64> = self.trial.iter().zip(&x0).map(|(a, b)| a - b).collect();
                let y: Vec<f64> = g.iter().zip(&g0).map(|(a, b)| a - b).collect();
                // Only pairs of positive curvature keep the inverse Hessian estimate positive.
                if dot(&s, &y) > 1e-12 * dot(&y, &y).max(1e-300) {
                    if self.history.len() == self.memory {
                        self.history.pop_front();
                    }
                    self.history.push_back((s, y));
                }
            }
            self.accepted = Some((self.trial.clone(), f, g.to_vec()));
            self.new_direction();
        } else {
            self.step *= 0.5;
            if self.step < MIN_STEP {
                self.history.clear();
                self.new_direction();
            }
        }
        let (x, _, _) = self.accepted.as_ref().expect("a point was accepted");
        self.trial = x
            .iter()
            .zip(&self.direction)
            .map(|(a, d)| a + self.step * d)
            .collect();
        accept
    }

    /// -H g by the two-loop recursion from the accepted point, at a step of 1; the steepest
    /// direction scaled to `first_step` when there is no curvature or -H g does not descend.
    fn new_direction(&mut self) {
        let (_, _, g) = self.accepted.as_ref().expect("a point was accepted");
        let g_norm = dot(g, g).sqrt();
        let steepest = |scale: f64| g.iter().map(|v| -v * scale).collect::<Vec<f64>>();
        self.step = 1.0;
        if g_norm == 0.0 || !g_norm.is_finite() {
            self.direction = vec![0.0; g.len()];
            return;
        }
        if let Some((s, y)) = self.history.back() {
            let gamma = dot(s, y) / dot(y, y);
            let mut q = g.clone();
            let mut a = vec![0.0; self.history.len()];
            for (k, (s, y)) in self.history.iter().enumerate().rev() {
                a[k] = dot(s, &q) / dot(y, s);
                q.iter_mut().zip(y).for_each(|(q, y)| *q -= a[k] * y);
            }
            q.iter_mut().for_each(|q| *q *= gamma);
            for (k, (s, y)) in self.history.iter().enumerate() {
                let b = dot(y, &q) / dot(y, s);
                q.iter_mut().zip(s).for_each(|(q, s)| *q += (a[k] - b) * s);
            }
            let d: Vec<f64> = q.iter().map(|v| -v).collect();
            if dot(&d, g) < 0.0 {
                self.direction = d;
                return;
            }
            self.history.clear();
        }
        self.direction = steepest(self.first_step / g_norm);
    }
}

#[cfg(test)]
mod tests {
    use super::Lbfgs;

    /// Runs `evals` evaluations of `f` (value and gradient) from `x0`; the best point and value.
    fn minimise(
        f: impl Fn(&[f64]) -> (f64, Vec<f64>),
        x0: Vec<f64>,
        evals: usize,
    ) -> (Vec<f64>, f64) {
        let mut opt = Lbfgs::new(x0, 0.1, 10);
        for _ in 0..evals {
            let (v, g) = f(opt.point());
            opt.tell(v, &g);
        }
        let (x, v) = opt.best();
        (x.to_vec(), v)
    }

    #[test]
    fn a_quadratic_bowl_is_solved_in_a_few_evaluations() {
        // f = sum_i c_i (x_i - t_i)^2, condition number 1,000: steepest descent would need
        // hundreds of steps, L-BFGS about one per dimension.
        let c: Vec<f64> = (0..8).map(|i| 10f64.powf(i as f64 * 3.0 / 7.0)).collect();
        let t: Vec<f64> = (0..8).map(|i| (i as f64 * 0.7).sin()).collect();
        let f = |x: &[f64]| {
            let v = (0..8).map(|i| c[i] * (x[i] - t[i]).powi(2)).sum();
            let g = (0..8).map(|i| 2.0 * c[i] * (x[i] - t[i])).collect();
            (v, g)
        };
        let (x, v) = minimise(f, vec![0.0; 8], 60);
        assert!(v < 1e-10, "{v}");
        for (a, b) in x.iter().zip(&t) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn rosenbrock_reaches_its_minimum() {
        let f = |x: &[f64]| {
            let (a, b) = (x[0], x[1]);
            let v = (1.0 - a).powi(2) + 100.0 * (b - a * a).powi(2);
            let g = vec![
                -2.0 * (1.0 - a) - 400.0 * a * (b - a * a),
                200.0 * (b - a * a),
            ];
            (v, g)
        };
        let (x, v) = minimise(f, vec![-1.2, 1.0], 200);
        assert!(v < 1e-8, "{v} at {x:?}");
        assert!(
            (x[0] - 1.0).abs() < 1e-3 && (x[1] - 1.0).abs() < 1e-3,
            "{x:?}"
        );
    }

    #[test]
    fn a_non_finite_loss_is_a_rejected_step_not_a_result() {
        // Past x = 1 the loss is NaN: the search backs off and still finds the minimum at 0.5.
        let f = |x: &[f64]| {
            if x[0] > 1.0 {
                (f64::NAN, vec![f64::NAN])
            } else {
                ((x[0] - 0.5).powi(2), vec![2.0 * (x[0] - 0.5)])
            }
        };
        let mut opt = Lbfgs::new(vec![-3.0], 10.0, 5);
        let mut accepted = 0;
        for _ in 0..60 {
            let (v, g) = f(opt.point());
            accepted += usize::from(opt.tell(v, &g));
        }
        let (x, v) = opt.best();
        assert!(v.is_finite() && (x[0] - 0.5).abs() < 1e-6, "{x:?} {v}");
        assert!(accepted >= 2);
    }
}
