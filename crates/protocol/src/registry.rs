//! The one list of the protocol's messages. A type is a [`Message`] only by
//! its line here, and that line gives it its decoder to JSON (`hmc echo`), its
//! schema (`hmc schemas`, the recordings) and its place in [`MESSAGES`]; the
//! tests check that each one has golden bytes and, for a run's, a route in the
//! simulated network of the machine tests.

use crate::json::{schema_of, to_json, Entry};
use crate::{
    BatchResult, Command, Correction, ForceSample, Header, JobOffer, Message, PlantState,
    ResultAck, Status, Task, TaskRequest,
};

/// [`Message::MAX_BYTES`] of the Monte Carlo work messages (16 MiB): a batch's
/// results grow with its seeds.
pub const MAX_WORK_MESSAGE_BYTES: usize = 16 << 20;

macro_rules! messages {
    (run: $($run:ident),+; work: $($work:ident),+ $(;)?) => {
        $(impl Message for $run {
            const NAME: &'static str = stringify!($run);
            fn header(&self) -> &Header {
                &self.header
            }
        })+
        $(impl Message for $work {
            const NAME: &'static str = stringify!($work);
            const MAX_BYTES: usize = MAX_WORK_MESSAGE_BYTES;
            fn header(&self) -> &Header {
                &self.header
            }
        })+

        /// The type names of the messages of a run (plant, agents, supervisor).
        pub const RUN_MESSAGES: &[&str] = &[$(stringify!($run)),+];

        /// The type names of every message: a run's, then the Monte Carlo
        /// workers'.
        pub const MESSAGES: &[&str] = &[$(stringify!($run),)+ $(stringify!($work)),+];

        /// Every message with its decoder and schema, in the order of [`MESSAGES`].
        pub(crate) const REGISTRY: &[Entry] = &[
            $(Entry { name: stringify!($run), to_json: to_json::<$run>, schema: schema_of::<$run> },)+
            $(Entry { name: stringify!($work), to_json: to_json::<$work>, schema: schema_of::<$work> },)+
        ];
    };
}

messages! {
    run: ForceSample, Correction, PlantState, Command, Status;
    work: JobOffer, TaskRequest, Task, BatchResult, ResultAck;
}
