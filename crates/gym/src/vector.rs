//! The native vector env (`VecTrials`): N trials in SIMD lanes, and its pickling.

use super::*;

/// Many trials of one configuration stepped in SIMD lanes, one agent
/// external and the other in `other`'s seat, with Gymnasium's next-step autoreset.
#[pyclass(module = "hmc_gym._native")]
pub(crate) struct VecTrials {
    env: VecEnv,
    config: Config,
    seats: [Seat; 2],
    /// The external agent's index (0 or 1).
    agent: usize,
    /// The threads beside the caller's that share a step.
    helpers: Helpers,
    /// Actions in units of the envelope, observations float32 in units of
    /// [`FORCE_SCALE_N`].
    normalize: bool,
}

/// Arrays of one vector step: observations `(N, 2)`, rewards, terminated,
/// truncated, and the infos `{"cost": costs (0 for an environment the step
/// reset), "_cost": all true}`.
type VecArrays<'py> = (
    Bound<'py, PyAny>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyDict>,
);

/// The actions of a vector step as floats: a numeric array (or anything
/// numpy makes one of) of shape `(n,)` or `(n, 1)`, every value finite.
fn vector_actions(actions: &Bound<'_, PyAny>, n: usize) -> PyResult<Vec<f64>> {
    let converted;
    let array = match actions.cast::<PyArrayDyn<f64>>() {
        Ok(array) => array,
        Err(_) => {
            let numpy = actions.py().import("numpy")?;
            let given = numpy.call_method1("asarray", (actions,))?;
            let kind: String = given.getattr("dtype")?.getattr("kind")?.extract()?;
            if !matches!(kind.as_str(), "i" | "u" | "f") {
                return Err(PyTypeError::new_err(format!(
                    "actions of dtype {}: expected numbers (dx in mm)",
                    given.getattr("dtype")?
                )));
            }
            converted = numpy
                .call_method1("asarray", (given, numpy.getattr("float64")?))?
                .cast_into::<PyArrayDyn<f64>>()?;
            &converted
        }
    };
    let shape = array.shape().to_vec();
    if shape != [n] && shape != [n, 1] {
        return Err(PyValueError::new_err(format!(
            "actions of shape {}: expected ({n}, 1) or ({n},) (dx in mm)",
            python_shape(&shape)
        )));
    }
    let values: Vec<f64> = array.try_readonly()?.as_array().iter().copied().collect();
    if let Some((env, value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "the action of environment {env} is {}: expected a finite dx in mm",
            non_finite(*value)
        )));
    }
    Ok(values)
}

/// A shape as Python prints a tuple.
fn python_shape(shape: &[usize]) -> String {
    match shape {
        [one] => format!("({one},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(usize::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// A non-finite float as Python prints it.
fn non_finite(value: f64) -> &'static str {
    match value {
        v if v.is_nan() => "nan",
        v if v > 0.0 => "inf",
        _ => "-inf",
    }
}

/// The trips of a vector step as Gymnasium's vector infos: `infos["safety"]`
/// (a column of `n` for each field of a trip, and its mask) and
/// `infos["_safety"]`, what `VectorEnv._add_info` makes of the trips' infos
/// one by one (their agents, values and limits are numbers: an environment
/// has no e-stop), built at once: many environments of a learner that tries
/// large steps trip at every step.
fn trip_columns<'py>(
    py: Python<'py>,
    n: usize,
    trips: &[(usize, &hmc_safety::Trip)],
) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyArray1<bool>>)> {
    let mut mask = vec![false; n];
    for &(env, _) in trips {
        mask[env] = true;
    }
    let safety = PyDict::new(py);
    let objects = |f: &dyn Fn(&hmc_safety::Trip) -> Option<Py<PyAny>>| {
        let mut column: Vec<Py<PyAny>> = (0..n).map(|_| py.None()).collect();
        for &(env, trip) in trips {
            if let Some(value) = f(trip) {
                column[env] = value;
            }
        }
        PyArray1::from_vec(py, column)
    };
    let set = |name: &str, column: Bound<'py, PyAny>| -> PyResult<()> {
        safety.set_item(name, column)?;
        safety.set_item(format!("_{name}"), mask.clone().into_pyarray(py))
    };
    let numbers = |f: &dyn Fn(&hmc_safety::Trip) -> f64| {
        let mut column = vec![0.0; n];
        for &(env, trip) in trips {
            column[env] = f(trip);
        }
        column.into_pyarray(py).into_any()
    };
    let integers = |f: &dyn Fn(&hmc_safety::Trip) -> i64| {
        let mut column = vec![0i64; n];
        for &(env, trip) in trips {
            column[env] = f(trip);
        }
        column.into_pyarray(py).into_any()
    };
    set(
        "cause",
        objects(&|t| Some(PyString::new(py, t.cause.name()).into_any().unbind())).into_any(),
    )?;
    set("agent", integers(&|t| i64::from(t.agent.unwrap_or(0))))?;
    set("tick", integers(&|t| t.tick as i64))?;
    set("time_s", numbers(&|t| t.time_s))?;
    set("value", numbers(&|t| t.value.unwrap_or(f64::NAN)))?;
    set("limit", numbers(&|t| t.limit.unwrap_or(f64::NAN)))?;
    set(
        "from",
        objects(&|t| {
            t.from
                .as_ref()
                .map(|from| PyString::new(py, from).into_any().unbind())
        })
        .into_any(),
    )?;
    Ok((safety, mask.into_pyarray(py)))
}

/// The trips of a vector step as columns (`trip_columns`), or `None`.
type VecTrips<'py> = Option<(Bound<'py, PyDict>, Bound<'py, PyArray1<bool>>)>;

/// A vector step: its arrays, the ends other than trips, and the trips.
type VecStep<'py> = (VecArrays<'py>, Vec<(usize, PyEnd)>, VecTrips<'py>);

#[pymethods]
impl VecTrials {
    /// `num_envs` trials; the caller plays agent `agent`, the other agent is
    /// `other` ("rlnn" or "off"); `threads` > 1 steps the batches on that many threads.
    #[new]
    #[pyo3(signature = (num_envs, agent, other="rlnn", config=None, set=None, threads=1, learning=None, normalize=false))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        num_envs: usize,
        agent: &Bound<'_, PyAny>,
        other: &str,
        config: Option<PathBuf>,
        set: Option<&Bound<'_, PyDict>>,
        threads: usize,
        learning: Option<&str>,
        normalize: bool,
    ) -> PyResult<Self> {
        if num_envs == 0 {
            return Err(PyValueError::new_err("num_envs=0: expected at least 1"));
        }
        let id = agent_id(agent)?;
        let config = load_config(config, set, learning)?;
        let other_seat = seat(other)?;
        if other_seat == Seat::External {
            return Err(PyValueError::new_err(
                "other=\"external\": the vector plays one agent; expected \"rlnn\" or \"off\"",
            ));
        }
        let mut seats = [other_seat; 2];
        seats[id.index()] = Seat::External;
        let helpers = helpers(threads)?;
        let env = VecEpisodes::new(&config, seats, num_envs, &[])
            .map(VecEnv::from)
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(Self {
            env,
            config,
            seats,
            agent: id.index(),
            helpers,
            normalize,
        })
    }

    /// Resets every environment (or those of `mask`), with `seeds[i]` for
    /// environment `i` (`None`: its stream's next); the observations `(N, 2)`.
    #[pyo3(signature = (seeds, mask=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seeds: Vec<Option<Bound<'py, PyAny>>>,
        mask: Option<Vec<bool>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let seeds: Vec<Option<u64>> = seeds
            .iter()
            .map(|s| seed_arg(s.as_ref()))
            .collect::<PyResult<_>>()?;
        self.env
            .reset(&seeds, mask.as_deref())
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let n = self.env.episodes().len();
        let episodes = self.env.episodes();
        Ok(self.observations(py, (0..n).map(|env| episodes.observations(env)[self.agent])))
    }

    /// One step of every environment with `actions[i]` (mm) for environment
    /// `i`: the arrays of the step (terminated: the plant left its range or
    /// the safety layer tripped), `(i, end)` for each that ended otherwise
    /// than by a trip, and the trips' infos (`trip_columns`), if any tripped.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<VecStep<'py>> {
        let n = self.env.episodes().len();
        let actions = vector_actions(actions, n)?;
        let agent = self.agent;
        let scale = if self.normalize {
            self.config.agent.dx_max_mm
        } else {
            1.0
        };
        let pairs: Vec<[f64; 2]> = actions
            .iter()
            .map(|&a| {
                let mut pair = [0.0; 2];
                pair[agent] = a * scale;
                pair
            })
            .collect();
        let (env, helpers) = (&mut self.env, &self.helpers);
        let steps = py
            .detach(|| env.step(&pairs, Some(helpers)))
            .map_err(step_error)?;
        let mut rewards = Vec::with_capacity(n);
        let mut costs = Vec::with_capacity(n);
        let (mut terminated, mut truncated) = (vec![false; n], vec![false; n]);
        let mut ended = Vec::new();
        let mut trips = Vec::new();
        for (i, s) in steps.iter().enumerate() {
            rewards.push(s.rewards[agent]);
            costs.push(s.cost);
            match &s.end {
                Some(End::Tripped(trip)) => {
                    terminated[i] = true;
                    trips.push((i, trip));
                }
                Some(end) => {
                    let end = end_for_python(end);
                    terminated[i] = end.0 == "terminated";
                    truncated[i] = end.0 == "truncated";
                    ended.push((i, end));
                }
                None => {}
            }
        }
        let infos = PyDict::new(py);
        infos.set_item("cost", costs.into_pyarray(py))?;
        infos.set_item("_cost", vec![true; n].into_pyarray(py))?;
        Ok((
            (
                self.observations(py, steps.iter().map(|s| s.observations[agent])),
                rewards.into_pyarray(py),
                terminated.into_pyarray(py),
                truncated.into_pyarray(py),
                infos,
            ),
            ended,
            (!trips.is_empty())
                .then(|| trip_columns(py, n, &trips))
                .transpose()?,
        ))
    }

    /// Whether actions and observations are normalized.
    #[getter]
    fn normalize(&self) -> bool {
        self.normalize
    }

    /// Each environment's current seed.
    fn seeds(&self) -> Vec<u64> {
        let envs = self.env.episodes();
        (0..envs.len()).map(|i| envs.seed(i)).collect()
    }

    /// How many environments run alone, out of step with their batch.
    #[getter]
    fn alone(&self) -> usize {
        self.env.episodes().alone()
    }

    /// The envelope `|dx| <= dx_max_mm` (mm).
    #[getter]
    fn dx_max_mm(&self) -> f64 {
        self.config.agent.dx_max_mm
    }

    /// Control ticks in an episode.
    #[getter]
    fn ticks(&self) -> u64 {
        self.config.trial.ticks(self.config.plant.control_rate_hz)
    }

    /// How many threads share a step.
    #[getter]
    fn threads(&self) -> usize {
        self.helpers.threads()
    }

    /// A copy (a clone, with helper threads of its own: faster than
    /// pickling's replay, the same bits).
    fn __deepcopy__(&self, _memo: &Bound<'_, PyAny>) -> PyResult<Self> {
        Ok(Self {
            env: self.env.clone(),
            config: self.config.clone(),
            seats: self.seats,
            agent: self.agent,
            helpers: helpers(self.helpers.threads())?,
            normalize: self.normalize,
        })
    }

    /// Pickles as what rebuilds it (`_restore_vec`): the configuration, the
    /// seats, the threads and the vector's state (each batch's seeds and
    /// actions since it began, replayed on unpickling; the seed streams; the
    /// pending autoresets).
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Reduced<'py>> {
        let state = self.env.state();
        let units: Vec<(Vec<Option<usize>>, PyEpisodesState<'py>)> = state
            .units
            .iter()
            .map(|(members, episodes)| (members.clone(), episodes_state_for_python(py, episodes)))
            .collect();
        let args = (
            self.config.to_toml(),
            self.seats.map(seat_name),
            self.agent,
            self.helpers.threads(),
            self.normalize,
            units,
            state.streams,
            state.pending,
        );
        reduced(py, "_restore_vec", args)
    }
}

impl VecTrials {
    /// The external agent's observations `(N, 2)`: float64 in N, or float32
    /// in units of [`FORCE_SCALE_N`] when normalized.
    fn observations<'py>(
        &self,
        py: Python<'py>,
        pairs: impl ExactSizeIterator<Item = [f64; 2]>,
    ) -> Bound<'py, PyAny> {
        let n = pairs.len();
        if self.normalize {
            let mut obs = Array2::<f32>::zeros((n, 2));
            for (i, [now, before]) in pairs.enumerate() {
                obs[[i, 0]] = (now / FORCE_SCALE_N) as f32;
                obs[[i, 1]] = (before / FORCE_SCALE_N) as f32;
            }
            obs.into_pyarray(py).into_any()
        } else {
            let mut obs = Array2::<f64>::zeros((n, 2));
            for (i, [now, before]) in pairs.enumerate() {
                obs[[i, 0]] = now;
                obs[[i, 1]] = before;
            }
            obs.into_pyarray(py).into_any()
        }
    }
}

/// Helpers for `threads` threads in all, at least 1.
fn helpers(threads: usize) -> PyResult<Helpers> {
    if threads == 0 {
        return Err(PyValueError::new_err("threads=0: expected at least 1"));
    }
    Helpers::new(threads).map_err(|e| PyValueError::new_err(format!("threads={threads}: {e}")))
}

/// The [`VecTrials`] of its `__reduce__`.
#[pyfunction]
#[allow(clippy::type_complexity, clippy::too_many_arguments)]
pub(crate) fn _restore_vec(
    config_toml: &str,
    seats: [String; 2],
    agent: usize,
    threads: usize,
    normalize: bool,
    units: Vec<(Vec<Option<usize>>, (Vec<u64>, Vec<u8>))>,
    streams: Vec<(u64, u128)>,
    pending: Vec<bool>,
) -> PyResult<VecTrials> {
    let config = config_from_toml(config_toml)?;
    let seats = [seat(&seats[0])?, seat(&seats[1])?];
    if seats.get(agent) != Some(&Seat::External) {
        return Err(PyValueError::new_err(format!(
            "the state's agent index {agent}: not the external seat of {seats:?}"
        )));
    }
    let units = units
        .into_iter()
        .map(|(members, (seeds, actions))| {
            Ok((members, episodes_state_from_python(seeds, &actions)?))
        })
        .collect::<PyResult<_>>()?;
    let state = VecEnvState {
        units,
        streams,
        pending,
    };
    Ok(VecTrials {
        env: VecEnv::restored(&config, seats, &state).map_err(state_error)?,
        helpers: helpers(threads)?,
        config,
        seats,
        agent,
        normalize,
    })
}
