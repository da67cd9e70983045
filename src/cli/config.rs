//! `unrealnet config`: the configuration from the code itself, for people
//! and for deployment checks (`deploy/validate.py` calls these instead of
//! reading the Rust source).
//!
//! * `unrealnet config defaults`: every field with its default, as TOML;
//! * `unrealnet config check --config F [--env K=V]...`: F parsed and
//!   validated exactly as `serve` would (with the given environment
//!   overrides, or the process's own with `--use-env`); the first bad field
//!   is named and the exit status is 1;
//! * `unrealnet config env`: the `UNREALNET_*` variables `serve` reads.

use crate::config::{Config, ENV_VARS};
use clap::{Args, Subcommand};
use std::collections::HashMap;
use std::path::PathBuf;

/// Arguments of `unrealnet config`.
#[derive(Debug, Args)]
pub struct ConfigArgs {
    /// What to print or check.
    #[command(subcommand)]
    pub command: ConfigCommand,
}

/// The `config` subcommands.
#[derive(Debug, Subcommand)]
pub enum ConfigCommand {
    /// Print the default configuration (every field) as TOML.
    Defaults,
    /// Parse and validate a config file as `serve` would; names the bad field.
    Check {
        /// The TOML file.
        #[arg(long)]
        config: PathBuf,
        /// An environment override `UNREALNET_X=value` to apply (repeatable).
        #[arg(long = "env", value_name = "KEY=VALUE")]
        env: Vec<String>,
        /// Apply this process's own `UNREALNET_*` environment as well.
        #[arg(long)]
        use_env: bool,
    },
    /// List the `UNREALNET_*` environment variables the service reads.
    Env,
}

/// Runs `unrealnet config`.
pub fn run(a: &ConfigArgs) -> anyhow::Result<()> {
    match &a.command {
        ConfigCommand::Defaults => {
            print!("{}", toml::to_string_pretty(&Config::default())?);
            Ok(())
        }
        ConfigCommand::Env => {
            for v in ENV_VARS {
                println!("{v}");
            }
            Ok(())
        }
        ConfigCommand::Check {
            config,
            env,
            use_env,
        } => {
            let mut vars = HashMap::new();
            for kv in env {
                let (k, v) = kv.split_once('=').ok_or_else(|| {
                    crate::Error::invalid("env", format!("`{kv}` is not KEY=VALUE"))
                })?;
                if !ENV_VARS.contains(&k) {
                    return Err(crate::Error::invalid(
                        "env",
                        format!(
                            "`{k}` is not a variable unrealnet reads ({})",
                            ENV_VARS.join(", ")
                        ),
                    )
                    .into());
                }
                vars.insert(k.to_string(), v.to_string());
            }
            let mut c = Config::from_file(config)?;
            if *use_env {
                c.apply_env()?;
            }
            c.apply_vars(|k| vars.get(k).cloned())?;
            unrealnet_api::validate(c)?;
            println!("ok: {}", config.display());
            Ok(())
        }
    }
}
