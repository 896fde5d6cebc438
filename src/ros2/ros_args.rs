//! ROS 2's own command-line arguments, as `ros2 run` and a launch file's
//! `Node` action pass them: everything after `--ros-args` (up to `--`) is
//! ROS's, not hoi's. hoi takes the ones a node of its kind has use for:
//!
//! - `-r __node:=NAME` and `-r __ns:=/NAMESPACE`: the node's name and namespace;
//! - `-r FROM:=TO`: a topic remap (`/detections:=/camera/detections`; hoi's
//!   topics are absolute, so a relative FROM is read under `/`);
//! - `-p KEY:=VALUE`: a key of the `[ros2]` section (`answer_topic`,
//!   `reliability`, `depth`, `domain_id`, …), applied over the flags.
//!
//! Anything else (`--params-file`, `--log-level`, `-e`) is refused with what
//! to use instead, rather than ignored.

use std::ffi::OsString;

use anyhow::{Result, bail};

use super::Ros2Config;

/// What `--ros-args` said.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RosArgs {
    pub node: Option<String>,
    pub namespace: Option<String>,
    /// Topic remaps, FROM → TO, in order.
    pub remaps: Vec<(String, String)>,
    /// `[ros2]` keys and their values, in order.
    pub params: Vec<(String, String)>,
}

impl RosArgs {
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }

    /// `config` with these arguments over it, validated (the message names
    /// the argument at fault).
    pub fn over(&self, config: &Ros2Config) -> Result<Ros2Config> {
        let mut c = config.clone();
        if !self.params.is_empty() {
            let full = crate::config::Config {
                ros2: c,
                ..Default::default()
            };
            let sets: Vec<String> = self
                .params
                .iter()
                .map(|(k, v)| format!("ros2.{k}={v}"))
                .collect();
            c = full
                .with_sets(&sets)
                .map_err(|e| anyhow::anyhow!("--ros-args -p: {e}"))?
                .ros2;
        }
        if let Some(n) = &self.node {
            c.node = n.clone();
        }
        if let Some(ns) = &self.namespace {
            c.namespace = ns.clone();
        }
        for (from, to) in &self.remaps {
            let from = absolute(from);
            for topic in [
                &mut c.detections_topic,
                &mut c.answer_topic,
                &mut c.pose_topic,
            ] {
                if *topic == from {
                    *topic = absolute(to);
                }
            }
            if let Some(t) = c.label_topic.as_mut()
                && *t == from
            {
                *t = absolute(to);
            }
        }
        c.validate()
            .map_err(|e| anyhow::anyhow!("--ros-args: {e}"))?;
        Ok(c)
    }
}

fn absolute(topic: &str) -> String {
    if topic.starts_with('/') {
        topic.to_string()
    } else {
        format!("/{topic}")
    }
}

/// The command line without its `--ros-args … [--]` parts, and what they said.
pub fn split(args: impl IntoIterator<Item = OsString>) -> Result<(Vec<OsString>, RosArgs)> {
    let mut hoi = Vec::new();
    let mut ros = RosArgs::default();
    let mut args = args.into_iter();
    while let Some(a) = args.next() {
        if a != "--ros-args" {
            hoi.push(a);
            continue;
        }
        while let Some(r) = args.next() {
            let r = r.to_string_lossy().into_owned();
            match r.as_str() {
                "--" => break,
                "--ros-args" => {}
                "-r" | "--remap" => {
                    let (from, to) = pair(&r, args.next())?;
                    match from.as_str() {
                        "__node" | "__name" => ros.node = Some(to),
                        "__ns" => ros.namespace = Some(to),
                        _ => ros.remaps.push((from, to)),
                    }
                }
                "-p" | "--param" => ros.params.push(pair(&r, args.next())?),
                "--params-file" => bail!(
                    "--ros-args --params-file: hoi does not read ROS parameter files; give each key with -p KEY:=VALUE, or put it in the [ros2] section of a config (see docs/ros2.md)"
                ),
                other => bail!(
                    "--ros-args {other}: hoi takes -r __node:=NAME, -r __ns:=/NS, -r FROM:=TO and -p KEY:=VALUE (see docs/ros2.md)"
                ),
            }
        }
    }
    Ok((hoi, ros))
}

/// `X:=Y` after `-r` / `-p`.
fn pair(flag: &str, value: Option<OsString>) -> Result<(String, String)> {
    let Some(value) = value else {
        bail!("--ros-args {flag}: expected NAME:=VALUE after it");
    };
    let value = value.to_string_lossy();
    match value.split_once(":=") {
        Some((k, v)) if !k.is_empty() => Ok((k.to_string(), v.to_string())),
        _ => bail!("--ros-args {flag} {value}: expected NAME:=VALUE"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(line: &str) -> Vec<OsString> {
        line.split_whitespace().map(OsString::from).collect()
    }

    #[test]
    fn a_launch_files_arguments_are_split_from_hois() {
        let (hoi, ros) = split(args(
            "hoi ros2 --run r --ros-args -r __node:=kitchen -r __ns:=/robot1 -r detections:=/camera/detections -p answer_topic:=/robot1/activity -- --depth 5",
        ))
        .unwrap();
        assert_eq!(hoi, args("hoi ros2 --run r --depth 5"));
        assert_eq!(ros.node.as_deref(), Some("kitchen"));
        assert_eq!(ros.namespace.as_deref(), Some("/robot1"));
        let c = ros.over(&Ros2Config::default()).unwrap();
        assert_eq!(c.detections_topic, "/camera/detections");
        assert_eq!(c.answer_topic, "/robot1/activity");
        assert_eq!(
            (c.node.as_str(), c.namespace.as_str()),
            ("kitchen", "/robot1")
        );
        let (_, none) = split(args("hoi ros2 --run r")).unwrap();
        assert!(none.is_empty());
    }

    #[test]
    fn what_hoi_does_not_take_is_named() {
        let e = split(args("hoi ros2 --ros-args --params-file p.yaml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("-p KEY:=VALUE"), "{e}");
        let e = split(args("hoi ros2 --ros-args -r nothing"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("expected NAME:=VALUE"), "{e}");
        let e = split(args("hoi ros2 --ros-args --log-level debug"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("--ros-args --log-level"), "{e}");
        let (_, ros) = split(args("hoi ros2 --ros-args -p depth:=0")).unwrap();
        let e = ros.over(&Ros2Config::default()).unwrap_err().to_string();
        assert!(
            e.contains("--ros-args -p") && e.contains("ros2.depth"),
            "{e}"
        );
    }
}
