//! A run's recording from Python: `replay_verify(path)` recomputes it and says
//! whether it is what the processes computed ([`hmc_recording::verify`]);
//! `load_run(path)` gives its ticks as numpy arrays.

use hmc_recording::{RecordedRun, Scope, VerifyError};
use numpy::IntoPyArray;
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::collections::BTreeMap;
use std::path::PathBuf;

fn load(path: &PathBuf) -> PyResult<RecordedRun> {
    let shown = path.display();
    let bytes =
        std::fs::read(path).map_err(|e| PyOSError::new_err(format!("cannot read {shown}: {e}")))?;
    hmc_recording::read(&bytes).map_err(|e| PyValueError::new_err(format!("{shown}: {e}")))
}

/// Recomputes the run of the recording at `path` (the agents and, unless
/// `agents_only`, the plant model) and compares every message bit for bit,
/// as `hmc replay --verify` does. Returns a dict: `verified` (bool),
/// `message` (what the command prints), `ticks`, `partial`, `plant`,
/// `agents`, and `divergence` (`None`, or a dict with `tick`, `message`,
/// `field`, `recorded`, `recomputed`). Raises OSError if the file does not
/// read and ValueError if it is not an hmc recording.
#[pyfunction]
#[pyo3(signature = (path, agents_only = false))]
pub fn replay_verify<'py>(
    py: Python<'py>,
    path: PathBuf,
    agents_only: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let run = load(&path)?;
    let scope = if agents_only {
        Scope::AgentsOnly
    } else {
        Scope::Everything
    };
    let result = py.detach(|| hmc_recording::verify(&run, scope));
    let out = PyDict::new(py);
    match result {
        Ok(v) => {
            out.set_item("verified", true)?;
            out.set_item("message", v.to_string())?;
            out.set_item("ticks", v.ticks)?;
            out.set_item("partial", v.partial)?;
            out.set_item("plant", v.plant)?;
            out.set_item("agents", v.agents)?;
            out.set_item("divergence", py.None())?;
        }
        Err(error) => {
            out.set_item("verified", false)?;
            out.set_item("message", error.to_string())?;
            let divergence = match &error {
                VerifyError::Diverged(d) => {
                    let item = PyDict::new(py);
                    item.set_item("tick", d.tick)?;
                    item.set_item("message", &d.message)?;
                    item.set_item("field", &d.field)?;
                    item.set_item("recorded", &d.recorded)?;
                    item.set_item("recomputed", &d.recomputed)?;
                    item.into_any()
                }
                VerifyError::Config(_) => py.None().into_bound(py),
            };
            out.set_item("divergence", divergence)?;
        }
    }
    Ok(out)
}

/// The recording at `path` as arrays: a dict with `meta` (the `hmc.run`
/// record, a dict of strings: `config_toml`, `seed`, `clock`, ...), `tick`
/// (uint64) and one array per column of ticks.csv (float64 for figures,
/// bool for `held1`, `held2`, `hold`; a list of str for `mode`), one entry per
/// complete tick of the recording.
#[pyfunction]
pub fn load_run<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let run = load(&path)?;
    let ticks: Vec<_> = run.ticks().into_iter().filter(|t| t.complete()).collect();
    let mut floats: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut flags: BTreeMap<String, Vec<bool>> = BTreeMap::new();
    let mut texts: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for tick in &ticks {
        let row = tick.row.as_ref().expect("a complete tick has its row");
        let serde_json::Value::Object(columns) =
            serde_json::to_value(row).map_err(|e| PyValueError::new_err(e.to_string()))?
        else {
            unreachable!("a row serializes to an object");
        };
        for (name, value) in columns {
            match value {
                serde_json::Value::Bool(b) => flags.entry(name).or_default().push(b),
                serde_json::Value::String(s) => texts.entry(name).or_default().push(s),
                v => floats
                    .entry(name)
                    .or_default()
                    .push(v.as_f64().unwrap_or(f64::NAN)),
            }
        }
    }
    let out = PyDict::new(py);
    out.set_item("meta", run.meta.to_map())?;
    let index: Vec<u64> = ticks.iter().map(|t| t.tick).collect();
    out.set_item("tick", index.into_pyarray(py))?;
    for (name, column) in floats {
        out.set_item(name, column.into_pyarray(py))?;
    }
    for (name, column) in flags {
        out.set_item(name, column.into_pyarray(py))?;
    }
    for (name, column) in texts {
        out.set_item(name, PyList::new(py, column)?)?;
    }
    Ok(out)
}
