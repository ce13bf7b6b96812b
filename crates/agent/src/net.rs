//! A feedforward net with one hidden layer of logistic units and bias terms on
//! both layers: the shape of the paper's control net and reinforcement estimator.

use nalgebra::{DMatrix, DVector, Vector3};
use rand::Rng;
use rand_distr::{Distribution, Uniform};
use serde::{Deserialize, Serialize};

/// Number of net inputs: `F(t)`, `F(t - dt)` and the constant bias input 1.
pub const INPUTS_WITH_BIAS: usize = 3;

/// The logistic function `1 / (1 + e^-v)`.
#[inline]
pub fn logistic(v: f64) -> f64 {
    1.0 / (1.0 + (-v).exp())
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
        for j in 0..self.hidden_units() {
            let activation = self.hidden_weights.row(j).transpose().dot(&inputs);
            pass.hidden[j] = logistic(activation);
        }
        let sum = self.output_weights.dot(&pass.hidden);
        pass.output = match self.output_unit {
            OutputUnit::Linear => sum,
            OutputUnit::Logistic => logistic(sum),
        };
        pass.output
    }

    /// Gradient step for a pass: the output weights move by
    /// `output_rate * delta * z_j`, and `delta` is back-propagated through the
    /// (old) output weights and the logistic hidden units to move the hidden
    /// weights by `hidden_rate * delta_j * u_i`. `delta` is the error at the output
    /// unit's weighted sum (already multiplied by the output unit's derivative).
    pub fn update(&mut self, pass: &ForwardPass, delta: f64, output_rate: f64, hidden_rate: f64) {
        for j in 0..self.hidden_units() {
            let z = pass.hidden[j];
            let hidden_delta = delta * self.output_weights[j] * z * (1.0 - z);
            let step = hidden_rate * hidden_delta;
            for i in 0..INPUTS_WITH_BIAS {
                self.hidden_weights[(j, i)] += step * pass.inputs[i];
            }
        }
        self.output_weights
            .axpy(output_rate * delta, &pass.hidden, 1.0);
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
