//! The system tests, as one test binary (Zenoh is linked once): the real
//! binaries started as processes, one module per theme. Every `.rs` file of
//! `tests/` is a module here; `layers::every_test_file_is_a_module_of_the_suite`
//! fails when one is not, so no test file is left out unseen.

mod agent_rules;
mod common;

mod bad_input;
mod batch;
mod cli;
mod distributed;
mod faults;
mod gym;
mod inspect;
mod layers;
mod lifecycle;
mod multihost;
mod rogue;
mod runtimes;
mod security;
mod shards;
mod view;
