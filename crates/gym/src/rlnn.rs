//! The paper's RLNN as a Python learner (`Rlnn`), and its pickling.

use super::*;

/// The paper's RLNN as an online learner: called once per control tick with
/// its agent's observation, it learns from the reward of its last action and
/// returns its next correction, following the configuration's phases.
#[pyclass(module = "hmc_gym._native")]
#[derive(Clone)]
pub(crate) struct Rlnn {
    agent: Agent,
    id: AgentId,
    config: Config,
    /// The force of every tick taken (what its state replays).
    forces: Vec<f64>,
    last: Option<AgentOutput>,
}

#[pymethods]
impl Rlnn {
    /// The RLNN of agent `agent` (1 or 2) in the trial with seed `seed`
    /// (default: the configuration's), as `hmc simulate --seed` starts it.
    #[new]
    #[pyo3(signature = (agent, seed=None, config=None, set=None, learning=None))]
    fn new(
        agent: &Bound<'_, PyAny>,
        seed: Option<&Bound<'_, PyAny>>,
        config: Option<PathBuf>,
        set: Option<&Bound<'_, PyDict>>,
        learning: Option<&str>,
    ) -> PyResult<Self> {
        let id = agent_id(agent)?;
        let seed = seed_arg(seed)?;
        let mut config = load_config(config, set, learning)?;
        if let Some(seed) = seed {
            config.trial.seed = seed;
        }
        Ok(Self::of(config, id))
    }

    /// The action for `observation` (`[F(t), F(t - dt)]`, N, a sequence or
    /// array of two numbers; its own delay line holds `F(t - dt)`): `[dx]` in
    /// mm, as the environments take it.
    fn __call__<'py>(
        &mut self,
        py: Python<'py>,
        observation: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let wrong = || {
            PyTypeError::new_err(format!(
                "observation {}: expected [F(t), F(t - dt)], two numbers in N",
                observation
                    .repr()
                    .map_or_else(|_| "?".into(), |r| r.to_string())
            ))
        };
        if observation.is_instance_of::<PyString>() || observation.len().ok() != Some(2) {
            return Err(wrong());
        }
        let force = observation.get_item(0).map_err(|_| wrong())?;
        if force.is_instance_of::<PyBool>() || force.is_instance_of::<PyString>() {
            return Err(wrong());
        }
        let force_n: f64 = force.extract().map_err(|_| wrong())?;
        Ok(PyArray1::from_slice(py, &[self.act(force_n)?]))
    }

    /// The correction (mm) for this tick's force reading `force_n` (N).
    fn act(&mut self, force_n: f64) -> PyResult<f64> {
        if !force_n.is_finite() {
            return Err(PyValueError::new_err(format!(
                "force {force_n}: expected a finite reading in N"
            )));
        }
        let rate = self.config.plant.control_rate_hz;
        let tick = self.forces.len() as u64;
        let mode = self.config.trial.modes_at_tick(tick, rate)[self.id.index()];
        let out = self.agent.step(force_n, mode);
        self.forces.push(force_n);
        self.last = Some(out);
        Ok(out.dx_mm)
    }

    /// Ticks taken.
    #[getter]
    fn tick(&self) -> u64 {
        self.forces.len() as u64
    }

    /// A copy (a clone: faster than pickling's replay, the same bits).
    fn __deepcopy__(&self, _memo: &Bound<'_, PyAny>) -> Self {
        self.clone()
    }

    /// Pickles as what rebuilds it (`_restore_rlnn`): its configuration, its
    /// agent and the forces it was given, replayed on unpickling.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Reduced<'py>> {
        let args = (
            self.config.to_toml(),
            self.id.number(),
            f64_bytes(py, self.forces.iter().copied()),
        );
        reduced(py, "_restore_rlnn", args)
    }

    /// The agent's number.
    #[getter]
    fn agent(&self) -> u8 {
        self.id.number()
    }

    /// The seed of its trial.
    #[getter]
    fn seed(&self) -> u64 {
        self.config.trial.seed
    }

    /// What it did at the last tick: `dx_mm`, `mu_mm`, `sigma_mm`, `reward`,
    /// `reward_estimate`, `clipped` (`None` before the first).
    #[getter]
    fn last<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(out) = self.last else {
            return Ok(None);
        };
        let dict = PyDict::new(py);
        dict.set_item("dx_mm", out.dx_mm)?;
        dict.set_item("mu_mm", out.mu_mm)?;
        dict.set_item("sigma_mm", out.sigma_mm)?;
        dict.set_item("reward", out.reward)?;
        dict.set_item("reward_estimate", out.reward_estimate)?;
        dict.set_item("clipped", out.clipped)?;
        Ok(Some(dict))
    }

    /// Refuses a run whose configuration (TOML, as the supervisor hands it
    /// out) or seed is not this learner's, naming the first difference.
    fn check_run(&self, config_toml: &str, seed: u64) -> PyResult<()> {
        let run = Config::from_toml(config_toml)
            .map_err(|e| PyValueError::new_err(format!("the run's configuration: {e}")))?;
        if seed != self.config.trial.seed {
            return Err(PyValueError::new_err(format!(
                "the run has seed {seed}, this Rlnn seed {}",
                self.config.trial.seed
            )));
        }
        let (ours, theirs) = (to_value(&self.config), to_value(&run));
        match hmc_config::first_difference(&ours, &theirs) {
            None => Ok(()),
            Some((key, mine, run)) => Err(PyValueError::new_err(format!(
                "the run's configuration differs from this Rlnn's at `{key}`: {run} in the run, \
                 {mine} here"
            ))),
        }
    }
}

impl Rlnn {
    /// A fresh learner of agent `id` in the trial of `config`.
    fn of(config: Config, id: AgentId) -> Self {
        Self {
            agent: Agent::for_trial(&config.agent, config.trial.seed, id),
            id,
            config,
            forces: Vec::new(),
            last: None,
        }
    }
}

/// The [`Rlnn`] of its `__reduce__`.
#[pyfunction]
pub(crate) fn _restore_rlnn(config_toml: &str, agent: u8, forces: &[u8]) -> PyResult<Rlnn> {
    let config = config_from_toml(config_toml)?;
    let id = agent_of_number(agent.into()).ok_or_else(|| {
        PyValueError::new_err(format!("the state's agent {agent}: expected 1 or 2"))
    })?;
    let mut rlnn = Rlnn::of(config, id);
    for force_n in f64s_of_bytes(forces, "forces")? {
        rlnn.act(force_n)?;
    }
    Ok(rlnn)
}
