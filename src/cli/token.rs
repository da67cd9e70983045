//! `unrealnet token`: bearer tokens for `[auth]` (src/api/auth.rs).
//!
//! * `unrealnet token new --name N --role robot --robots a,fleet-b-*`:
//!   a fresh random token on the first line of stdout (give it to the
//!   client; it is stored nowhere), then its `[[tokens]]` entry for the
//!   tokens file (only the token's SHA-256);
//! * `unrealnet token hash`: reads a token on stdin, prints its SHA-256 hex.

use crate::service::auth::{TokenTable, token_sha256_hex};
use clap::{Args, Subcommand};
use std::io::Read;

/// Arguments of `unrealnet token`.
#[derive(Debug, Args)]
pub struct TokenArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: TokenCommand,
}

/// The `token` subcommands.
#[derive(Debug, Subcommand)]
pub enum TokenCommand {
    /// Print a fresh random token, then its tokens-file entry (hash only).
    New {
        /// The entry's name (shown in logs and refusals).
        #[arg(long)]
        name: String,
        /// robot, planner or admin.
        #[arg(long)]
        role: String,
        /// Robot ids or globs (`fleet-a-*`), comma-separated; robot role only.
        #[arg(long, value_delimiter = ',')]
        robots: Vec<String>,
    },
    /// Read a token on stdin (one line), print its SHA-256 hex.
    Hash,
}

fn toml_str(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

/// The `[[tokens]]` entry of a token whose SHA-256 hex is `sha256`.
pub fn entry(name: &str, sha256: &str, role: &str, robots: &[String]) -> String {
    let mut e = format!(
        "[[tokens]]\nname = {}\nsha256 = \"{sha256}\"\nrole = {}\n",
        toml_str(name),
        toml_str(role)
    );
    if !robots.is_empty() {
        let list: Vec<String> = robots.iter().map(|r| toml_str(r)).collect();
        e += &format!("robots = [{}]\n", list.join(", "));
    }
    e
}

/// A fresh token: `unrealnet_` and 64 hex digits (256 random bits).
pub fn fresh_token() -> anyhow::Result<String> {
    let mut b = [0u8; 32];
    crate::api::tls::provider()
        .secure_random
        .fill(&mut b)
        .map_err(|_| anyhow::anyhow!("the system random source failed"))?;
    let hex: String = b.iter().map(|x| format!("{x:02x}")).collect();
    Ok(format!("unrealnet_{hex}"))
}

/// Runs `unrealnet token`.
pub fn run(a: &TokenArgs) -> anyhow::Result<()> {
    match &a.command {
        TokenCommand::Hash => {
            let mut s = String::new();
            std::io::stdin().read_to_string(&mut s)?;
            let token = s.trim();
            if token.is_empty() {
                anyhow::bail!("no token on stdin");
            }
            println!("{}", token_sha256_hex(token));
            Ok(())
        }
        TokenCommand::New { name, role, robots } => {
            let token = fresh_token()?;
            let e = entry(name, &token_sha256_hex(&token), role, robots);
            // the same checks the service applies to the file
            TokenTable::parse(&e, "the new entry")?;
            println!("{token}");
            print!("{e}");
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn new_entries_load_and_match_their_token() {
        let t = fresh_token().unwrap();
        assert_eq!(t.len(), 10 + 64);
        let e = entry(
            "fleet a",
            &token_sha256_hex(&t),
            "robot",
            &["fleet-a-*".into()],
        );
        let table = TokenTable::parse(&e, "e").unwrap();
        let p = table.lookup(&t).unwrap();
        assert!(p.covers("fleet-a-3") && !p.covers("fleet-b-3"));
        assert!(table.lookup("unrealnet_other").is_none());
        assert_ne!(fresh_token().unwrap(), t);
    }
}
