//! The supervisor's record of a run: every tick as MCAP (JSON messages with
//! JSON schemas, so Foxglove and PlotJuggler open it) and as CSV.
//!
//! Both files are written as `NAME.partial` while the run goes on and renamed
//! when it ends, so a finished file is always complete; after a crash the
//! `.partial` files hold everything up to the last flush (at most a second).

use crate::rows::TraceRow;
use anyhow::Context;
use hmc_protocol::{AgentId, Correction, ForceSample, Keys, PlantState};
use hmc_supervisor::TickRecord;
use schemars::JsonSchema;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::SystemTime;

/// Ticks between two flushes of the files.
const FLUSH_EVERY_TICKS: u64 = 100;

/// Both recording files of one run.
pub struct Recording {
    mcap: mcap::Writer<BufWriter<File>>,
    csv: csv::Writer<BufWriter<File>>,
    channels: Channels,
    sequence: u32,
    files: [(PathBuf, PathBuf); 2],
}

/// MCAP channel ids.
struct Channels {
    state: u16,
    forces: [u16; 2],
    corrections: [u16; 2],
    tick: u16,
}

fn partial(path: &Path) -> PathBuf {
    let mut name = path.file_name().expect("a file name").to_os_string();
    name.push(".partial");
    path.with_file_name(name)
}

fn add_channel<T: JsonSchema>(
    writer: &mut mcap::Writer<BufWriter<File>>,
    topic: &str,
) -> anyhow::Result<u16> {
    let schema = serde_json::to_vec(&schemars::schema_for!(T))?;
    let name = std::any::type_name::<T>()
        .rsplit("::")
        .next()
        .unwrap_or("message");
    let schema_id = writer.add_schema(name, "jsonschema", &schema)?;
    Ok(writer.add_channel(schema_id, topic, "json", &BTreeMap::new())?)
}

impl Recording {
    /// Creates `DIR/run.mcap` and `DIR/ticks.csv` (as `.partial` files).
    pub fn create(dir: &Path, keys: &Keys) -> anyhow::Result<Self> {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let mcap_path = dir.join("run.mcap");
        let csv_path = dir.join("ticks.csv");
        let open = |path: &Path| -> anyhow::Result<BufWriter<File>> {
            let file = File::create(partial(path))
                .with_context(|| format!("cannot create {}", partial(path).display()))?;
            Ok(BufWriter::new(file))
        };
        let options = mcap::WriteOptions::new()
            .compression(None)
            .profile("")
            .library(concat!("hmc ", env!("CARGO_PKG_VERSION")));
        let mut mcap = options.create(open(&mcap_path)?)?;
        let channels = Channels {
            state: add_channel::<PlantState>(&mut mcap, &keys.plant_state())?,
            forces: [
                add_channel::<ForceSample>(&mut mcap, &keys.force(AgentId::One))?,
                add_channel::<ForceSample>(&mut mcap, &keys.force(AgentId::Two))?,
            ],
            corrections: [
                add_channel::<Correction>(&mut mcap, &keys.correction(AgentId::One))?,
                add_channel::<Correction>(&mut mcap, &keys.correction(AgentId::Two))?,
            ],
            tick: add_channel::<TraceRow>(
                &mut mcap,
                &format!("{}/supervisor/tick", keys.namespace()),
            )?,
        };
        Ok(Self {
            mcap,
            csv: csv::Writer::from_writer(open(&csv_path)?),
            channels,
            sequence: 0,
            files: [
                (partial(&mcap_path), mcap_path),
                (partial(&csv_path), csv_path),
            ],
        })
    }

    fn write<T: Serialize>(
        &mut self,
        channel: u16,
        log_time_ns: u64,
        message: &T,
    ) -> anyhow::Result<()> {
        let publish_time = SystemTime::now()
            .duration_since(SystemTime::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time: log_time_ns,
            publish_time,
        };
        self.mcap
            .write_to_known_channel(&header, &serde_json::to_vec(message)?)?;
        Ok(())
    }

    /// Records one tick: the wire messages it consisted of and the combined row.
    /// The force samples, which only agent `i` subscribes to, are rebuilt from
    /// the plant's state message, which carries the same readings.
    pub fn record(
        &mut self,
        tick: &TickRecord,
        state: &PlantState,
        corrections: [Option<&Correction>; 2],
    ) -> anyhow::Result<()> {
        let log_time = (tick.observation.time_s * 1e9).round() as u64;
        self.write(self.channels.state, log_time, state)?;
        for i in 0..2 {
            let force = ForceSample {
                header: state.header,
                time_s: state.time_s,
                force_n: [state.f1_n, state.f2_n][i],
            };
            self.write(self.channels.forces[i], log_time, &force)?;
            if let Some(correction) = corrections[i] {
                self.write(self.channels.corrections[i], log_time, correction)?;
            }
        }
        let row = TraceRow::from(tick);
        self.write(self.channels.tick, log_time, &row)?;
        self.csv.serialize(&row)?;
        if tick.observation.tick.is_multiple_of(FLUSH_EVERY_TICKS) {
            self.csv.flush()?;
            self.mcap.flush()?;
        }
        Ok(())
    }

    /// Completes both files and gives them their final names; returns them.
    pub fn finish(mut self) -> anyhow::Result<[PathBuf; 2]> {
        self.mcap.finish()?;
        let mut mcap_file = self.mcap.into_inner();
        mcap_file.flush()?;
        mcap_file.get_ref().sync_all()?;
        let mut csv_file = self.csv.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?;
        csv_file.flush()?;
        csv_file.get_ref().sync_all()?;
        for (from, to) in &self.files {
            std::fs::rename(from, to)
                .with_context(|| format!("cannot rename {} to {}", from.display(), to.display()))?;
        }
        Ok(self.files.map(|(_, path)| path))
    }
}
