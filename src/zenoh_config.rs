//! The Zenoh sessions hoi opens (`hoi robot`'s fleet, `hoi ros2` over
//! rmw_zenoh): settings given key by key, a JSON5 file read over hoi's
//! defaults rather than in place of them, and the one line that says what a
//! session will do on the network.

use std::path::Path;

use anyhow::{Context as _, Result, anyhow};

/// With `RUST_LOG` set (`RUST_LOG=zenoh_transport=debug`, say), zenoh's own
/// log on standard error: links opened and closed, messages dropped. Standard
/// output stays hoi's answers alone.
pub fn log_from_env() {
    if std::env::var_os("RUST_LOG").is_none() {
        return;
    }
    let _ = tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .try_init();
}

/// Sets `key` to the JSON5 `value`, naming both when zenoh refuses it.
pub fn set(config: &mut zenoh::Config, key: &str, value: &str) -> Result<()> {
    config
        .insert_json5(key, value)
        .map_err(|e| anyhow!("zenoh option {key} = {value}: {e}"))
}

/// Sets every value the JSON5 file at `path` gives, key by key, over
/// `config`: a file that names only its endpoints keeps hoi's defaults of
/// everything else (zenoh's own reading of a file would put zenoh's defaults
/// back: multicast scouting on, 1 GiB messages).
pub fn overlay_file(config: &mut zenoh::Config, path: &Path) -> Result<()> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let value: serde_json::Value = json5::from_str(&text)
        .map_err(|e| anyhow!("{}: not a zenoh configuration (JSON5): {e}", path.display()))?;
    overlay(config, "", &value, &path.display().to_string())
}

/// `value` set under `key`, one leaf at a time; `origin` names where it came
/// from in errors.
pub fn overlay(
    config: &mut zenoh::Config,
    key: &str,
    value: &serde_json::Value,
    origin: &str,
) -> Result<()> {
    match value {
        serde_json::Value::Object(m) if !m.is_empty() && key != "plugins" => {
            for (k, v) in m {
                let path = if key.is_empty() {
                    k.clone()
                } else {
                    format!("{key}/{k}")
                };
                overlay(config, &path, v, origin)?;
            }
            Ok(())
        }
        _ if key.is_empty() => Ok(()),
        leaf => config
            .insert_json5(key, &leaf.to_string())
            .map_err(|e| anyhow!("{origin}: zenoh option {key} = {leaf}: {e}")),
    }
}

/// What a session listens on and connects to, whether it announces itself,
/// and the largest message it takes in, in one line.
pub fn describe(config: &zenoh::Config) -> String {
    let get = |key: &str| config.get_json(key).unwrap_or_else(|_| "?".into());
    format!(
        "zenoh {}, listening on {}, connecting to {}, multicast scouting {}, messages up to {} bytes",
        get("mode").trim_matches('"'),
        get("listen/endpoints"),
        get("connect/endpoints"),
        if get("scouting/multicast/enabled") == "true" {
            "on"
        } else {
            "off"
        },
        get("transport/link/rx/max_message_size")
    )
}
