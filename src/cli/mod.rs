//! Command-line front-end: argument types and one function per subcommand.
//! The binary only parses arguments and prints errors.

pub mod bench;
pub mod config;
pub mod datagen;
pub mod demo;
pub mod export;
pub mod features;
pub mod pillarize;
pub mod predict;
pub mod query;
pub mod serve;
pub mod token;
pub mod traversability;

use clap::{Parser, Subcommand};

/// unrealnet: terrain features and traversability for legged robots.
#[derive(Debug, Parser)]
#[command(name = "unrealnet", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Compute the paper's mapping-baseline features of one cloud.
    Features(features::FeaturesArgs),
    /// Turn a feature map into traversability and Nav2 costs for a robot.
    Traversability(traversability::TraversabilityArgs),
    /// Generate training shards from a dense environment (simulated lidar + noising).
    Datagen(datagen::DatagenArgs),
    /// Write the network's pillar input for one cloud (parity checks with Python).
    Pillarize(pillarize::PillarizeArgs),
    /// The whole system on one machine: server, simulated robot over Zenoh, planner.
    Demo(demo::DemoArgs),
    /// Predict the learned features of one cloud with the ONNX model.
    Predict(predict::PredictArgs),
    /// Ask a running service over gRPC (the Rust client crate).
    Query(query::QueryArgs),
    /// Time the per-scan pipeline (the paper's timing table).
    Bench(bench::BenchArgs),
    /// Run the service: gRPC, HTTP/JSON + web view, Zenoh.
    Serve(serve::ServeArgs),
    /// Print the default configuration, or check a config file.
    Config(config::ConfigArgs),
    /// Load a service with a simulated fleet (Zenoh) and a planner (gRPC); report what it kept up with.
    Loadtest(Box<unrealnet_tools::LoadtestArgs>),
    /// Make a bearer token and its tokens-file entry, or hash one (`[auth]`).
    Token(token::TokenArgs),
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Features(a) => features::run(&a),
        Command::Traversability(a) => traversability::run(&a),
        Command::Datagen(a) => datagen::run(&a),
        Command::Pillarize(a) => pillarize::run(&a),
        Command::Serve(a) => serve::run(&a),
        Command::Predict(a) => predict::run(&a),
        Command::Demo(a) => demo::run(&a),
        Command::Bench(a) => bench::run(&a),
        Command::Query(a) => query::run(&a),
        Command::Config(a) => config::run(&a),
        Command::Loadtest(a) => unrealnet_tools::loadtest::run(&a),
        Command::Token(a) => token::run(&a),
    }
}

/// A `--threads` value, or every core when not given; at least 1.
pub(crate) fn threads_or_all_cores(threads: Option<usize>) -> usize {
    threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1)
}

pub(crate) use crate::util::ms_since;

/// `a,b,c;a,b,c;...` as groups of `n` finite numbers; errors name `flag`.
pub(crate) fn numbers(flag: &str, text: &str, n: usize) -> anyhow::Result<Vec<Vec<f64>>> {
    text.split(';')
        .filter(|g| !g.trim().is_empty())
        .enumerate()
        .map(|(i, g)| {
            let v: Vec<f64> = g
                .split(',')
                .map(|x| x.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|e| anyhow::anyhow!("{flag}: group {i} `{g}`: {e}"))?;
            if v.len() != n || !v.iter().all(|x| x.is_finite()) {
                anyhow::bail!("{flag}: group {i} `{g}` must be {n} finite numbers");
            }
            Ok(v)
        })
        .collect()
}

/// Creates the output folder, naming it in the error.
pub(crate) fn create_out_dir(dir: &std::path::Path) -> crate::Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| crate::Error::io(dir, e))
}

/// Writes pretty JSON, naming the file in the error.
pub(crate) fn write_json(path: &std::path::Path, value: &serde_json::Value) -> crate::Result<()> {
    let text = serde_json::to_string_pretty(value).unwrap_or_default();
    std::fs::write(path, text + "\n").map_err(|e| crate::Error::io(path, e))
}
