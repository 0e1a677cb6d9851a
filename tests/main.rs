//! The workspace's end-to-end tests, as one binary (as ripgrep builds its own): each module runs
//! the `lodestar` binary, or the libraries a user would, on real files, stores and servers. One
//! binary links candle once, where a binary per file linked it thirteen times.
//!
//! `cargo test -p lodestar-cli --test lodestar <module>::` runs one module's tests.

mod common;

mod architecture;
mod car_model;
mod eval_cli;
mod generate_cli;
mod hostile;
mod learning;
mod near_optimal;
mod object_store_s3;
mod plan_cli;
mod quickstart;
mod readme;
mod redaction;
mod retrain_cli;
mod train_cli;
