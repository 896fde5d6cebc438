//! `hoi config show | schema`: the resolved config of a file and `--set`
//! overrides, and every key with its type, default and doc line.

use std::path::PathBuf;

use anyhow::Result;

use crate::config::{Config, schema};

#[derive(clap::Subcommand, Debug)]
pub enum ConfigCommand {
    /// Print the config a run would use: the file (or the defaults) with the
    /// `--set` overrides applied, checked like `hoi train` checks it.
    Show {
        /// Config file (TOML) [default: no file: every key's default].
        #[arg(long)]
        config: Option<PathBuf>,
        /// Override one key: `--set train.learning_rate=3e-4` (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
    },
    /// Print every key with its type, default and meaning.
    Schema {
        /// As the README's Markdown table.
        #[arg(long)]
        markdown: bool,
    },
}

pub fn run(command: ConfigCommand) -> Result<()> {
    match command {
        ConfigCommand::Show { config, sets } => {
            print!("{}", Config::resolve(config.as_deref(), &sets)?.to_toml());
        }
        ConfigCommand::Schema { markdown } => {
            print!(
                "{}",
                if markdown {
                    schema::markdown()
                } else {
                    schema::text()
                }
            );
        }
    }
    Ok(())
}
