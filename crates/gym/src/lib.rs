//! `hmc_gym._native`: the Python bindings of the environments of
//! [`hmc_experiments::env`] and of the paper's RLNN. Thin: every decision is in
//! the pure libraries; this file converts arguments, results and errors. The
//! Gymnasium and PettingZoo classes are Python (`python/hmc_gym/`).

use hmc_agent::{Agent, AgentId, AgentOutput, Mode};
use hmc_config::{Config, TrialConfig};
use hmc_experiments::env::{
    End, Episodes, EpisodesState, Helpers, Seat, SeedStream, StepError, VecEnv, VecEnvState,
    VecEpisodes,
};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyKeyError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyBytes, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use std::path::PathBuf;

mod protocol;
mod replay;
mod rlnn;
mod vector;

use rlnn::{_restore_rlnn, Rlnn};
use vector::{_restore_vec, VecTrials};

/// The project configuration of `config` (a TOML file; the paper's values
/// when `None`) with the overrides of `set` (`{"section.key": value}`) and
/// the schedule of `learning`, as the command line's `--config`, `--set`
/// and `--learning` take them.
fn load_config(
    config: Option<PathBuf>,
    set: Option<&Bound<'_, PyDict>>,
    learning: Option<&str>,
) -> PyResult<Config> {
    let mut overrides = Vec::new();
    if let Some(set) = set {
        for (key, value) in set.iter() {
            let key: String = key.extract().map_err(|_| {
                PyTypeError::new_err(format!(
                    "set: the key {key:?} is not a string: expected a dotted key such as \
                     \"plant.object.mass_kg\""
                ))
            })?;
            // A string is passed as the command line passes it (TOML, or a bare word).
            let text = match value.cast::<PyString>() {
                Ok(text) => text.to_string(),
                Err(_) => toml_text(&value)
                    .map_err(|e| PyTypeError::new_err(format!("set[{key:?}]: {e}")))?,
            };
            overrides.push(format!("{key}={text}"));
        }
    }
    let mut config = Config::load(config.as_deref(), &overrides).map_err(config_error)?;
    if let Some(learning) = learning {
        config.trial.phases = phases(learning)?;
        config.validate().map_err(config_error)?;
    }
    Ok(config)
}

/// A configuration's error with its causes, as `ValueError`.
fn config_error(e: hmc_config::ConfigError) -> PyErr {
    let mut message = e.to_string();
    let mut source = std::error::Error::source(&e);
    while let Some(cause) = source {
        message.push_str(&format!(": {cause}"));
        source = cause.source();
    }
    PyValueError::new_err(message)
}

/// The phases of `hmc simulate --learning NAME`.
fn phases(learning: &str) -> PyResult<Vec<hmc_config::Phase>> {
    Ok(match learning {
        "off" => TrialConfig::constant_phases(Mode::Off),
        "on" => TrialConfig::constant_phases(Mode::Learning),
        "typical" => TrialConfig::typical_phases(),
        "frozen" => TrialConfig::constant_phases(Mode::Frozen),
        _ => {
            return Err(PyValueError::new_err(format!(
                "learning={learning:?}: expected None (the configuration's phases), \"off\", \
                 \"on\", \"typical\" or \"frozen\", as hmc simulate --learning"
            )))
        }
    })
}

/// A configuration from its TOML (as [`Config::to_toml`] wrote it in a state).
fn config_from_toml(text: &str) -> PyResult<Config> {
    Config::from_toml(text)
        .map_err(|e| PyValueError::new_err(format!("the state's configuration: {e}")))
}

/// A Python value as TOML text: booleans, numbers, strings, and lists and
/// dicts of them.
fn toml_text(value: &Bound<'_, PyAny>) -> Result<String, String> {
    if let Ok(b) = value.cast::<PyBool>() {
        return Ok(b.is_true().to_string());
    }
    if value.is_instance_of::<PyInt>() {
        return value
            .extract::<i64>()
            .map(|i| i.to_string())
            .map_err(|_| format!("{value} does not fit a 64-bit integer"));
    }
    if let Ok(f) = value.cast::<PyFloat>() {
        return Ok(format!("{:?}", f.value()));
    }
    if let Ok(s) = value.cast::<PyString>() {
        return serde_json::to_string(&s.to_string()).map_err(|e| e.to_string());
    }
    if value.is_instance_of::<PyList>() || value.is_instance_of::<PyTuple>() {
        let items: Result<Vec<String>, String> = value
            .try_iter()
            .map_err(|e| e.to_string())?
            .map(|item| toml_text(&item.map_err(|e| e.to_string())?))
            .collect();
        return Ok(format!("[{}]", items?.join(", ")));
    }
    if let Ok(dict) = value.cast::<PyDict>() {
        let mut fields = Vec::new();
        for (k, v) in dict.iter() {
            let k: String = k
                .extract()
                .map_err(|_| format!("the key {k} is not a string"))?;
            let k = serde_json::to_string(&k).map_err(|e| e.to_string())?;
            fields.push(format!("{k} = {}", toml_text(&v)?));
        }
        return Ok(format!("{{{}}}", fields.join(", ")));
    }
    Err(format!(
        "{} of type {} has no TOML form: expected a bool, number, string, list or dict",
        value,
        value.get_type()
    ))
}

/// An agent's number (the int 1 or 2) as an [`AgentId`].
fn agent_id(agent: &Bound<'_, PyAny>) -> PyResult<AgentId> {
    if agent.is_instance_of::<PyBool>() || !agent.is_instance_of::<PyInt>() {
        return Err(PyTypeError::new_err(format!(
            "agent={}: expected the int 1 or 2, not {}",
            agent.repr()?,
            agent.get_type().name()?
        )));
    }
    agent
        .extract::<i64>()
        .ok()
        .and_then(agent_of_number)
        .ok_or_else(|| PyValueError::new_err(format!("agent={agent}: expected 1 or 2")))
}

/// Agent 1 or 2.
fn agent_of_number(number: i64) -> Option<AgentId> {
    match number {
        1 => Some(AgentId::One),
        2 => Some(AgentId::Two),
        _ => None,
    }
}

/// A seed, by the one rule of every entry point: `None` or an int with
/// `0 <= seed < 2**64` (numpy's integers too; not a bool).
fn seed_arg(seed: Option<&Bound<'_, PyAny>>) -> PyResult<Option<u64>> {
    let Some(seed) = seed.filter(|s| !s.is_none()) else {
        return Ok(None);
    };
    let integer = seed.is_instance_of::<PyInt>()
        || seed
            .py()
            .import("numpy")?
            .getattr("integer")
            .and_then(|t| seed.is_instance(&t))?;
    if seed.is_instance_of::<PyBool>() || !integer {
        return Err(PyTypeError::new_err(format!(
            "seed={}: expected an int or None",
            seed.repr()?
        )));
    }
    let value = seed.call_method0("__index__")?;
    value
        .extract::<u64>()
        .map(Some)
        .map_err(|_| PyValueError::new_err(format!("seed={value}: expected 0 <= seed < 2**64")))
}

/// `seed_arg` for Python: the seed as an int, or `None`.
#[pyfunction]
#[pyo3(signature = (seed))]
fn check_seed(seed: &Bound<'_, PyAny>) -> PyResult<Option<u64>> {
    seed_arg(Some(seed))
}

/// `agent_id` for Python: the agent's number.
#[pyfunction]
fn check_agent(agent: &Bound<'_, PyAny>) -> PyResult<u8> {
    agent_id(agent).map(|id| id.number())
}

/// A seat's name as the Python classes take it.
fn seat(name: &str) -> PyResult<Seat> {
    match name {
        "external" => Ok(Seat::External),
        "rlnn" => Ok(Seat::Rlnn),
        "off" => Ok(Seat::Off),
        _ => Err(PyValueError::new_err(format!(
            "other={name:?}: expected \"rlnn\" (the paper's learner) or \"off\" (dx = 0)"
        ))),
    }
}

/// A seat's name, as [`seat`] takes it.
fn seat_name(seat: Seat) -> &'static str {
    match seat {
        Seat::External => "external",
        Seat::Rlnn => "rlnn",
        Seat::Off => "off",
    }
}

/// Numbers as their little-endian bytes (a state's actions or forces).
fn f64_bytes<'py>(py: Python<'py>, values: impl Iterator<Item = f64>) -> Bound<'py, PyBytes> {
    let bytes: Vec<u8> = values.flat_map(f64::to_le_bytes).collect();
    PyBytes::new(py, &bytes)
}

/// The numbers of [`f64_bytes`]; `what` names them in the error.
fn f64s_of_bytes(bytes: &[u8], what: &str) -> PyResult<Vec<f64>> {
    if !bytes.len().is_multiple_of(8) {
        return Err(PyValueError::new_err(format!(
            "the state's {what}: {} bytes, not whole 8-byte floats",
            bytes.len()
        )));
    }
    Ok(bytes
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
        .collect())
}

/// Episodes' state for Python: the lanes' seeds and their actions as bytes.
type PyEpisodesState<'py> = (Vec<u64>, Bound<'py, PyBytes>);

fn episodes_state_for_python<'py>(py: Python<'py>, state: &EpisodesState) -> PyEpisodesState<'py> {
    (
        state.seeds.clone(),
        f64_bytes(py, state.actions.iter().flatten().copied()),
    )
}

fn episodes_state_from_python(seeds: Vec<u64>, actions: &[u8]) -> PyResult<EpisodesState> {
    let values = f64s_of_bytes(actions, "actions")?;
    if !values.len().is_multiple_of(2) {
        return Err(PyValueError::new_err(
            "the state's actions: an odd number of floats, not pairs",
        ));
    }
    Ok(EpisodesState {
        seeds,
        actions: values.chunks_exact(2).map(|p| [p[0], p[1]]).collect(),
    })
}

fn state_error(e: hmc_experiments::env::StateError) -> PyErr {
    PyValueError::new_err(format!("the state does not rebuild the environment: {e}"))
}

/// What `__reduce__` returns: a function of this module that rebuilds the
/// object, and its arguments.
type Reduced<'py> = (Bound<'py, PyAny>, Bound<'py, PyTuple>);

/// The [`Reduced`] of the function `name` of this module and `args`.
fn reduced<'py, A>(py: Python<'py>, name: &str, args: A) -> PyResult<Reduced<'py>>
where
    A: IntoPyObject<'py, Target = PyTuple, Output = Bound<'py, PyTuple>>,
    PyErr: From<A::Error>,
{
    let function = py.import("hmc_gym._native")?.getattr(name)?;
    Ok((function, args.into_pyobject(py)?))
}

fn step_error(e: StepError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// How an episode ended, as Python gets it.
type PyEnd = (&'static str, String);

/// How an episode ended, for Python: `("truncated", figures as JSON)`,
/// `("terminated", the plant's error)` or `("tripped", the safety stop as JSON)`.
fn end_for_python(end: &End) -> PyEnd {
    match end {
        End::Truncated(summary) => (
            "truncated",
            serde_json::to_string(summary).expect("a summary always serializes"),
        ),
        End::Terminated(error) => ("terminated", error.to_string()),
        End::Tripped(trip) => (
            "tripped",
            serde_json::to_string(trip).expect("a trip always serializes"),
        ),
    }
}

/// With `normalize`, an observation is the force in units of this (N), as
/// float32; an action is in units of the envelope.
const FORCE_SCALE_N: f64 = 10.0;

/// The agents' names in the environments, in actuator order.
const AGENT_NAMES: [&str; 2] = ["agent_1", "agent_2"];

/// An action that needs no conversion: a float, or a float64 array of one element.
fn fast_action(value: &Bound<'_, PyAny>) -> Option<f64> {
    if let Ok(f) = value.cast::<PyFloat>() {
        return Some(f.value());
    }
    let array = value.cast::<PyArray1<f64>>().ok()?.try_readonly().ok()?;
    match array.as_slice() {
        Ok([dx]) => Some(*dx),
        _ => None,
    }
}

/// One episode at a time, the seats as given: the engine of the PettingZoo
/// and Gymnasium classes.
#[pyclass(module = "hmc_gym._native")]
#[derive(Clone)]
struct Trial {
    config: Config,
    seats: [Seat; 2],
    episode: Episodes<1>,
    stream: SeedStream,
}

/// Observations of both agents, `((F1(t), F1(t - dt)), (F2(t), F2(t - dt)))`.
type Observations = ((f64, f64), (f64, f64));

/// What a step of [`Trial`] gives: the observations, both rewards, the
/// safety cost and the end, if the episode ended.
type TrialStep = (Observations, (f64, f64), f64, Option<PyEnd>);

fn observations_for_python(o: [[f64; 2]; 2]) -> Observations {
    ((o[0][0], o[0][1]), (o[1][0], o[1][1]))
}

#[pymethods]
impl Trial {
    /// A trial of the configuration, agent 1 in `seat_1`, agent 2 in `seat_2`
    /// ("external", "rlnn" or "off").
    #[new]
    #[pyo3(signature = (config=None, set=None, seat_1="external", seat_2="external", learning=None))]
    fn new(
        config: Option<PathBuf>,
        set: Option<&Bound<'_, PyDict>>,
        seat_1: &str,
        seat_2: &str,
        learning: Option<&str>,
    ) -> PyResult<Self> {
        let config = load_config(config, set, learning)?;
        let seats = [seat(seat_1)?, seat(seat_2)?];
        let episode = new_episode(&config, seats, [config.trial.seed])?;
        Ok(Self {
            stream: SeedStream::new(config.trial.seed),
            config,
            seats,
            episode,
        })
    }

    /// Starts the episode with `seed` (the stream's next when `None`); both
    /// agents' first observations.
    #[pyo3(signature = (seed=None))]
    fn reset(&mut self, seed: Option<&Bound<'_, PyAny>>) -> PyResult<Observations> {
        let seed = self.stream.next(seed_arg(seed)?);
        self.episode = new_episode(&self.config, self.seats, [seed])?;
        Ok(observations_for_python(self.episode.observations(0)))
    }

    /// One control tick with the external agents' corrections (mm):
    /// `(observations, (reward 1, reward 2), cost, end)`, `cost` 1.0 when the
    /// step crossed a safety limit (else 0.0), `end` as `end_for_python` or
    /// `None`.
    fn step(&mut self, dx_1_mm: f64, dx_2_mm: f64) -> PyResult<TrialStep> {
        let [transition] = self
            .episode
            .step(&[[dx_1_mm, dx_2_mm]])
            .map_err(step_error)?;
        let t = transition.ok_or_else(|| step_error(StepError::Ended))?;
        Ok((
            observations_for_python(t.observations),
            (t.rewards[0], t.rewards[1]),
            t.cost,
            t.end.as_ref().map(end_for_python),
        ))
    }

    /// PettingZoo's step in one call: `actions` maps `"agent_1"` and
    /// `"agent_2"` to their actions; `action` converts any value that is not
    /// a float or a one-element float64 array. Returns the observations,
    /// rewards, terminations (the plant left its range, or the safety layer
    /// tripped), truncations and infos (`{"cost": cost}`, the same for both)
    /// of both agents, and the end, if the episode ended (the caller adds to
    /// the infos then).
    fn step_agents<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyTuple>, Option<PyEnd>)> {
        let dict = actions.cast::<PyDict>().map_err(|_| {
            PyTypeError::new_err(format!(
                "actions {actions}: expected a dict {{agent: action}}"
            ))
        })?;
        if dict.len() != AGENT_NAMES.len() {
            for key in dict.keys() {
                if !key
                    .extract::<&str>()
                    .is_ok_and(|k| AGENT_NAMES.contains(&k))
                {
                    return Err(PyKeyError::new_err(format!(
                        "an action for {}, which is no agent: expected one for each of \
                         {AGENT_NAMES:?}",
                        key.repr()?
                    )));
                }
            }
        }
        let mut dx = [0.0; 2];
        for (value, name) in dx.iter_mut().zip(AGENT_NAMES) {
            let given = dict.get_item(name)?.ok_or_else(|| {
                PyKeyError::new_err(format!(
                    "no action for '{name}': expected one for each of {AGENT_NAMES:?}"
                ))
            })?;
            *value =
                fast_action(&given).map_or_else(|| action.call1((name, &given))?.extract(), Ok)?;
        }
        let (observations, rewards, cost, end) = self.step(dx[0], dx[1])?;
        let obs = [observations.0, observations.1];
        let per_agent = |f: &dyn Fn(usize) -> Bound<'py, PyAny>| -> PyResult<Bound<'py, PyDict>> {
            let d = PyDict::new(py);
            for (i, name) in AGENT_NAMES.iter().enumerate() {
                d.set_item(name, f(i))?;
            }
            Ok(d)
        };
        let done = |kinds: &[&str]| {
            let flag = end.as_ref().is_some_and(|e| kinds.contains(&e.0));
            per_agent(&|_| PyBool::new(py, flag).to_owned().into_any())
        };
        let infos = PyDict::new(py);
        for name in AGENT_NAMES {
            let info = PyDict::new(py);
            info.set_item("cost", cost)?;
            infos.set_item(name, info)?;
        }
        let out = PyTuple::new(
            py,
            [
                per_agent(&|i| PyArray1::from_slice(py, &[obs[i].0, obs[i].1]).into_any())?,
                per_agent(&|i| PyFloat::new(py, [rewards.0, rewards.1][i]).into_any())?,
                done(&["terminated", "tripped"])?,
                done(&["truncated"])?,
                infos,
            ],
        )?;
        Ok((out, end))
    }

    /// Both agents' observations of the current tick.
    fn observations(&self) -> Observations {
        observations_for_python(self.episode.observations(0))
    }

    /// The current control tick.
    #[getter]
    fn tick(&self) -> u64 {
        self.episode.tick()
    }

    /// What a picture of the current tick shows: `(time_s, desired object
    /// position (m), object position (m), F1 (N), F2 (N), the trial's
    /// duration (s))`, the forces as the agents read them.
    fn scene(&self) -> (f64, f64, f64, f64, f64, f64) {
        let plant = self.episode.plant_observation(0);
        let [[f_1, _], [f_2, _]] = self.episode.observations(0);
        (
            plant.time_s,
            plant.desired_position_m,
            plant.object_position_m,
            f_1,
            f_2,
            self.config.trial.duration_s,
        )
    }

    /// The episode's seed.
    #[getter]
    fn seed(&self) -> u64 {
        self.episode.seeds()[0]
    }

    /// The envelope `|dx| <= dx_max_mm` (mm).
    #[getter]
    fn dx_max_mm(&self) -> f64 {
        self.config.agent.dx_max_mm
    }

    /// A copy (a clone: faster than pickling's replay, the same bits).
    fn __deepcopy__(&self, _memo: &Bound<'_, PyAny>) -> Self {
        self.clone()
    }

    /// Pickles as what rebuilds it (`_restore_trial`): the configuration, the
    /// seats, the seed stream and the episode's seed and actions, replayed
    /// from the episode's start on unpickling.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Reduced<'py>> {
        let (seeds, actions) = episodes_state_for_python(py, &self.episode.state());
        let args = (
            self.config.to_toml(),
            self.seats.map(seat_name),
            self.stream.state(),
            seeds,
            actions,
        );
        reduced(py, "_restore_trial", args)
    }
}

/// The [`Trial`] of its `__reduce__`.
#[pyfunction]
fn _restore_trial(
    config_toml: &str,
    seats: [String; 2],
    stream: (u64, u128),
    seeds: Vec<u64>,
    actions: &[u8],
) -> PyResult<Trial> {
    let config = config_from_toml(config_toml)?;
    let seats = [seat(&seats[0])?, seat(&seats[1])?];
    let state = episodes_state_from_python(seeds, actions)?;
    Ok(Trial {
        episode: Episodes::replayed(&config, seats, &state).map_err(state_error)?,
        stream: SeedStream::resumed(stream),
        config,
        seats,
    })
}

fn new_episode<const N: usize>(
    config: &Config,
    seats: [Seat; 2],
    seeds: [u64; N],
) -> PyResult<Episodes<N>> {
    Episodes::new(config, seats, seeds).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// A configuration as a TOML value (for [`hmc_config::first_difference`]).
fn to_value(config: &Config) -> toml::Value {
    toml::Value::Table(
        config
            .to_toml()
            .parse()
            .expect("a configuration's TOML parses"),
    )
}

/// What an agent takes from a run's configuration (the TOML of its `Start`),
/// read as `hmc-agent` reads it (`Config::from_toml`: the paper's value for a
/// key left out, the same validation): `ticks` (what `hmc-agent` passes to
/// `AgentMachine::prepared`: `round(trial.duration_s * plant.control_rate_hz)`),
/// `dx_max_mm` (the envelope) and `seed`. A configuration that does not load
/// raises `ValueError` with its message.
#[pyfunction]
fn run_config<'py>(py: Python<'py>, config_toml: &str) -> PyResult<Bound<'py, PyDict>> {
    let config = Config::from_toml(config_toml)
        .map_err(|e| PyValueError::new_err(format!("the supervisor's configuration: {e}")))?;
    let dict = PyDict::new(py);
    dict.set_item("ticks", config.trial.ticks(config.plant.control_rate_hz))?;
    dict.set_item("dx_max_mm", config.agent.dx_max_mm)?;
    dict.set_item("seed", config.trial.seed)?;
    Ok(dict)
}

/// The names of every refusal cause of the protocol, as patterns (`<Type>`,
/// `<field>`, `<role>` stand for their parameters): what `hmc_gym.serve`
/// counts under must be among them (the Python tests check it).
#[pyfunction]
fn refusal_causes() -> Vec<String> {
    hmc_protocol::Cause::catalogue()
        .into_iter()
        .map(|(name, ..)| name)
        .collect()
}

/// The module `hmc_gym._native`.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(run_config, m)?)?;
    m.add_function(wrap_pyfunction!(refusal_causes, m)?)?;
    m.add("PROTOCOL_VERSION", hmc_protocol::PROTOCOL_VERSION)?;
    m.add("MAX_RUN_MESSAGE_BYTES", hmc_protocol::MAX_RUN_MESSAGE_BYTES)?;
    m.add("POSTCARD_ENCODING", hmc_protocol::POSTCARD_ENCODING)?;
    m.add("JSON_ENCODING", hmc_protocol::JSON_ENCODING)?;
    m.add_function(wrap_pyfunction!(protocol::reward, m)?)?;
    m.add_function(wrap_pyfunction!(protocol::agent_keys, m)?)?;
    m.add_function(wrap_pyfunction!(protocol::encode, m)?)?;
    m.add_function(wrap_pyfunction!(protocol::decode, m)?)?;
    m.add_function(wrap_pyfunction!(replay::replay_verify, m)?)?;
    m.add_function(wrap_pyfunction!(replay::load_run, m)?)?;
    m.add("FORCE_SCALE_N", FORCE_SCALE_N)?;
    m.add_function(wrap_pyfunction!(check_seed, m)?)?;
    m.add_function(wrap_pyfunction!(check_agent, m)?)?;
    m.add_function(wrap_pyfunction!(_restore_trial, m)?)?;
    m.add_function(wrap_pyfunction!(_restore_vec, m)?)?;
    m.add_function(wrap_pyfunction!(_restore_rlnn, m)?)?;
    m.add_class::<Trial>()?;
    m.add_class::<VecTrials>()?;
    m.add_class::<Rlnn>()?;
    Ok(())
}
