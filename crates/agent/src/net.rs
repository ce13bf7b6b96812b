//! A feedforward net with one hidden layer of logistic units and bias terms on
//! both layers: the shape of the paper's control net and reinforcement estimator.

use hmc_lanes::{Lane, Mask};
use nalgebra::{DMatrix, DVector, Vector3};
use rand::Rng;
use rand_distr::{Distribution, Uniform};
use serde::{Deserialize, Serialize};

/// Number of net inputs: `F(t)`, `F(t - dt)` and the constant bias input 1.
pub const INPUTS_WITH_BIAS: usize = 3;

/// The logistic function `1 / (1 + e^-v)`.
#[inline]
pub fn logistic(v: f64) -> f64 {
    logistic_lanes(v)
}

/// [`logistic`] in every lane.
#[inline(always)]
pub fn logistic_lanes<L: Lane>(v: L) -> L {
    L::splat(1.0) / ((-v).exp() + 1.0)
}

/// `a . b` summed in the order of nalgebra's `dot` for vectors of dynamic
/// length (eight partial sums, then the rest), so that a lane gives its bits.
#[inline(always)]
fn dot<L: Lane>(a: &[L], b: &[L]) -> L {
    let zero = L::splat(0.0);
    let mut acc = [zero; 8];
    let (a8, b8) = (a.chunks_exact(8), b.chunks_exact(8));
    let rest = a8.remainder().iter().zip(b8.remainder());
    for (a, b) in a8.zip(b8) {
        for ((acc, a), b) in acc.iter_mut().zip(a).zip(b) {
            *acc += *a * *b;
        }
    }
    let mut res = zero;
    for k in 0..4 {
        res += acc[k] + acc[k + 4];
    }
    for (a, b) in rest {
        res += *a * *b;
    }
    res
}

/// The three columns (`H` each) of a net's `H x 3` hidden weights.
#[inline(always)]
fn columns<L>(hidden_weights: &[L], h: usize) -> [&[L]; INPUTS_WITH_BIAS] {
    let (first, rest) = hidden_weights.split_at(h);
    let (second, third) = rest.split_at(h);
    [first, second, &third[..h]]
}

/// The three columns of [`columns`], mutable.
#[inline(always)]
fn columns_mut<L>(hidden_weights: &mut [L], h: usize) -> [&mut [L]; INPUTS_WITH_BIAS] {
    let (first, rest) = hidden_weights.split_at_mut(h);
    let (second, third) = rest.split_at_mut(h);
    [first, second, &mut third[..h]]
}

/// One forward pass of a net given by its weights (`hidden_weights` column
/// by column, `H x 3`; `output_weights` `H + 1`), one trial per lane: fills
/// `hidden` (`H + 1`, the bias output 1 last) and returns the output.
#[inline(always)]
pub fn forward_lanes<L: Lane>(
    hidden_weights: &[L],
    output_weights: &[L],
    output_unit: OutputUnit,
    inputs: &[L; INPUTS_WITH_BIAS],
    hidden: &mut [L],
) -> L {
    let h = output_weights.len() - 1;
    let [w0, w1, w2] = columns(hidden_weights, h);
    // The logistic units in three passes (`-v`, `e^-v`, `1 / (e^-v + 1)`,
    // the operations of [`logistic_lanes`]): each pass alone is vectorized,
    // where one loop of all three is not.
    for (((z, a), b), c) in hidden[..h].iter_mut().zip(w0).zip(w1).zip(w2) {
        *z = -(*a * inputs[0] + *b * inputs[1] + *c * inputs[2]);
        z.settle();
    }
    L::exp_all(&mut hidden[..h]);
    for z in &mut hidden[..h] {
        *z = L::splat(1.0) / (*z + 1.0);
        z.settle();
    }
    let sum = dot(output_weights, hidden);
    match output_unit {
        OutputUnit::Linear => sum,
        OutputUnit::Logistic => logistic_lanes(sum),
    }
}

/// [`Net::update`] in every lane where `apply` holds (the weights of the
/// other lanes are kept), for the pass of `inputs` and `hidden`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn update_lanes<L: Lane>(
    hidden_weights: &mut [L],
    output_weights: &mut [L],
    inputs: &[L; INPUTS_WITH_BIAS],
    hidden: &[L],
    delta: L,
    output_rate: f64,
    hidden_rate: f64,
    apply: L::Mask,
) {
    let h = output_weights.len() - 1;
    let [w0, w1, w2] = columns_mut(hidden_weights, h);
    let units = output_weights[..h].iter().zip(&hidden[..h]);
    for ((((v, z), a), b), c) in units.zip(w0).zip(w1).zip(w2) {
        let hidden_delta = delta * *v * *z * (L::splat(1.0) - *z);
        let step = hidden_delta * hidden_rate;
        for (w, input) in [a, b, c].into_iter().zip(inputs) {
            *w = L::select(apply, *w + step * *input, *w);
            w.settle();
        }
    }
    let rate = delta * output_rate;
    for (w, z) in output_weights.iter_mut().zip(hidden) {
        *w = L::select(apply, rate * *z + *w, *w);
        w.settle();
    }
}

/// A net with the buffers of its last forward pass, as the SRV unit uses it:
/// one trial ([`ScalarNet`]) or one trial per lane.
pub trait LaneNet<L: Lane> {
    /// Runs the net on `inputs` (bias last), keeping the pass; returns the output.
    fn forward(&mut self, inputs: [L; INPUTS_WITH_BIAS]) -> L;
    /// [`Net::update`] for the kept pass, in the lanes where `apply` holds.
    fn update(&mut self, delta: L, output_rate: f64, hidden_rate: f64, apply: L::Mask);
}

/// A [`Net`] and its [`ForwardPass`] buffer, one trial.
pub struct ScalarNet<'a> {
    /// The net.
    pub net: &'a mut Net,
    /// Its last pass.
    pub pass: &'a mut ForwardPass,
}

impl LaneNet<f64> for ScalarNet<'_> {
    #[inline]
    fn forward(&mut self, inputs: [f64; INPUTS_WITH_BIAS]) -> f64 {
        self.net.forward(Vector3::from(inputs), self.pass)
    }
    #[inline]
    fn update(&mut self, delta: f64, output_rate: f64, hidden_rate: f64, apply: bool) {
        if apply.any() {
            self.net.update(self.pass, delta, output_rate, hidden_rate);
        }
    }
}

/// Activation of the output unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum OutputUnit {
    /// Linear weighted sum (the control net's `mu`).
    Linear,
    /// Logistic (the reinforcement estimator's `r_hat`).
    Logistic,
}

/// Inputs and hidden outputs of one forward pass, kept for the update that
/// follows when the reward of that action is known.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ForwardPass {
    /// Inputs with the bias input last.
    pub inputs: Vector3<f64>,
    /// Hidden outputs `z_j`, with the bias output 1 last (length `H + 1`).
    pub hidden: DVector<f64>,
    /// Output of the net.
    pub output: f64,
}

impl ForwardPass {
    fn new(hidden_units: usize) -> Self {
        let mut hidden = DVector::zeros(hidden_units + 1);
        hidden[hidden_units] = 1.0;
        Self {
            inputs: Vector3::new(0.0, 0.0, 1.0),
            hidden,
            output: 0.0,
        }
    }
}

/// One single-hidden-layer net.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Net {
    /// Input-to-hidden weights, `H x 3` (last column: bias).
    hidden_weights: DMatrix<f64>,
    /// Hidden-to-output weights, `H + 1` (last: bias).
    output_weights: DVector<f64>,
    output_unit: OutputUnit,
}

impl Net {
    /// A net of `hidden_units` logistic units with weights uniform in
    /// `[-bound, bound]`, drawn row by row, hidden layer first.
    pub fn random(
        hidden_units: usize,
        output_unit: OutputUnit,
        bound: f64,
        rng: &mut impl Rng,
    ) -> Self {
        let uniform = Uniform::new_inclusive(-bound, bound).expect("finite weight bound");
        let hidden_weights = DMatrix::from_row_iterator(
            hidden_units,
            INPUTS_WITH_BIAS,
            (0..hidden_units * INPUTS_WITH_BIAS).map(|_| uniform.sample(rng)),
        );
        let output_weights = DVector::from_iterator(
            hidden_units + 1,
            (0..=hidden_units).map(|_| uniform.sample(rng)),
        );
        Self {
            hidden_weights,
            output_weights,
            output_unit,
        }
    }

    /// Number of hidden units `H`.
    pub fn hidden_units(&self) -> usize {
        self.hidden_weights.nrows()
    }

    /// Whether the net has `hidden_units` hidden units and matching weight shapes.
    pub fn is_shaped(&self, hidden_units: usize) -> bool {
        self.hidden_weights.shape() == (hidden_units, INPUTS_WITH_BIAS)
            && self.output_weights.len() == hidden_units + 1
    }

    /// Hidden-to-output weights (last: bias).
    pub fn output_weights(&self) -> &DVector<f64> {
        &self.output_weights
    }

    /// Input-to-hidden weights (`H x 3`, last column: bias).
    pub fn hidden_weights(&self) -> &DMatrix<f64> {
        &self.hidden_weights
    }

    /// A forward-pass buffer sized for this net.
    pub fn new_pass(&self) -> ForwardPass {
        ForwardPass::new(self.hidden_units())
    }

    /// Runs the net on `inputs` (bias last), filling `pass`; returns the output.
    pub fn forward(&self, inputs: Vector3<f64>, pass: &mut ForwardPass) -> f64 {
        pass.inputs = inputs;
        pass.output = forward_lanes(
            self.hidden_weights.as_slice(),
            self.output_weights.as_slice(),
            self.output_unit,
            &inputs.into(),
            pass.hidden.as_mut_slice(),
        );
        pass.output
    }

    /// The output unit.
    pub fn output_unit(&self) -> OutputUnit {
        self.output_unit
    }

    /// Gradient step for a pass: the output weights move by
    /// `output_rate * delta * z_j`, and `delta` is back-propagated through the
    /// (old) output weights and the logistic hidden units to move the hidden
    /// weights by `hidden_rate * delta_j * u_i`. `delta` is the error at the output
    /// unit's weighted sum (already multiplied by the output unit's derivative).
    pub fn update(&mut self, pass: &ForwardPass, delta: f64, output_rate: f64, hidden_rate: f64) {
        update_lanes(
            self.hidden_weights.as_mut_slice(),
            self.output_weights.as_mut_slice(),
            &pass.inputs.into(),
            pass.hidden.as_slice(),
            delta,
            output_rate,
            hidden_rate,
            true,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn squared_error(net: &Net, inputs: Vector3<f64>, target: f64) -> f64 {
        let mut pass = net.new_pass();
        let out = net.forward(inputs, &mut pass);
        0.5 * (target - out).powi(2)
    }

    /// The update with `delta = (target - y) * y'` is a step along minus the
    /// gradient of `0.5 (target - y)^2`: compare every weight's step with a
    /// central finite difference of the loss.
    fn check_gradient(unit: OutputUnit) {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let net = Net::random(6, unit, 0.5, &mut rng);
        let inputs = Vector3::new(0.8, -1.3, 1.0);
        let target = 0.3;
        let mut pass = net.new_pass();
        let y = net.forward(inputs, &mut pass);
        let derivative = match unit {
            OutputUnit::Linear => 1.0,
            OutputUnit::Logistic => y * (1.0 - y),
        };
        let rate = 1e-3;
        let mut stepped = net.clone();
        stepped.update(&pass, (target - y) * derivative, rate, rate);

        let h = 1e-6;
        let numeric = |perturb: &dyn Fn(&mut Net, f64)| {
            let mut plus = net.clone();
            perturb(&mut plus, h);
            let mut minus = net.clone();
            perturb(&mut minus, -h);
            (squared_error(&plus, inputs, target) - squared_error(&minus, inputs, target))
                / (2.0 * h)
        };
        for j in 0..=net.hidden_units() {
            let grad = numeric(&|n: &mut Net, d| n.output_weights[j] += d);
            let step = stepped.output_weights[j] - net.output_weights[j];
            assert!(
                (step + rate * grad).abs() < 1e-9,
                "output weight {j}: {step} vs {}",
                -rate * grad
            );
        }
        for j in 0..net.hidden_units() {
            for i in 0..INPUTS_WITH_BIAS {
                let grad = numeric(&|n: &mut Net, d| n.hidden_weights[(j, i)] += d);
                let step = stepped.hidden_weights[(j, i)] - net.hidden_weights[(j, i)];
                assert!(
                    (step + rate * grad).abs() < 1e-9,
                    "hidden weight {j},{i}: {step} vs {}",
                    -rate * grad
                );
            }
        }
    }

    #[test]
    fn linear_net_gradient_matches_finite_differences() {
        check_gradient(OutputUnit::Linear);
    }

    #[test]
    fn logistic_net_gradient_matches_finite_differences() {
        check_gradient(OutputUnit::Logistic);
    }

    #[test]
    fn weights_start_within_bound() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let net = Net::random(10, OutputUnit::Linear, 0.5, &mut rng);
        assert_eq!(net.hidden_weights().shape(), (10, 3));
        assert_eq!(net.output_weights().len(), 11);
        let all: Vec<f64> = net
            .hidden_weights()
            .iter()
            .chain(net.output_weights().iter())
            .copied()
            .collect();
        assert!(all.iter().all(|w| (-0.5..=0.5).contains(w)));
        assert!(all.iter().any(|w| *w > 0.25) && all.iter().any(|w| *w < -0.25));
    }
}
