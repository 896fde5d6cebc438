//! hoi: recognise what a person is doing from where things are.
//!
//! Positional observations (a face and the objects around it, as 3-D points)
//! become scene graphs, and graph neural networks classify them.
//!
//! | module | concept |
//! |---|---|
//! | [`cli`] | argument parsing: each subcommand's clap `Args` and a `run` that calls the library with plain arguments |
//! | [`config`] | the TOML config, its validation, `--set` overrides and the key schema |
//! | [`data`] | the positional CSV contract, the seed's wide format, camera lifting, augmentation, vocabularies, word vectors |
//! | [`models`] | the networks, one folder each: [`models::ecc`] (homecare), [`models::gcn_gru`] (industrial), and what they share |
//! | [`eval`] | a run's model on labelled data, as a report (`hoi eval`) |
//! | [`train`] | splits that cannot leak, the one training loop, schedules and early stopping, cross-validation, Ctrl-C, run directories, Adam / AdamW |
//! | [`checkpoint`] | safetensors checkpoints with a card and checksum, PyTorch-named export |
//! | [`report`] | the classification report, calibration, SVG charts, the HTML page |
//! | [`serve`] | answering graphs from files or a stream (`hoi infer`), the prediction lines, robots over Zenoh (`hoi robot`), detections on ROS 2 topics (`hoi ros2`) |
//! | [`ros2`] | ROS 2 with no ROS install: vision_msgs in CDR, bag import, the DDS node and the recorder (`hoi record`) |
//! | [`synth`] | generated datasets: homecare scenes, the factory floor |
//! | [`bench`] | speed measurements |
//! | [`device`] | backend selection, CPU threads, the process's peak memory |
//! | [`zenoh_config`] | the Zenoh sessions hoi opens: settings over safe defaults, a config file read key by key, the line that describes them |
//! | [`files`] | atomic writes of hoi's own files, and the manifests that say which they are |
#![forbid(unsafe_code)]

pub mod bench;
pub mod checkpoint;
pub mod cli;
pub mod config;
pub mod data;
pub mod device;
pub mod eval;
pub mod files;
pub mod models;
pub mod report;
pub mod ros2;
pub mod serve;
pub mod synth;
pub mod train;
#[cfg(any(feature = "robot", feature = "ros2"))]
pub mod zenoh_config;

#[cfg(test)]
mod testutil;

#[cfg(test)]
mod tests {
    /// Every public module is in the table above (a new module must say what
    /// it holds), and the table names no module that is gone.
    #[test]
    fn the_module_table_lists_every_module() {
        let text = include_str!("lib.rs");
        let mut modules: Vec<&str> = text
            .lines()
            .filter_map(|l| l.strip_prefix("pub mod ")?.strip_suffix(';'))
            .collect();
        let mut listed: Vec<&str> = text
            .lines()
            .filter_map(|l| l.strip_prefix("//! | [`")?.split('`').next())
            .collect();
        modules.sort_unstable();
        listed.sort_unstable();
        assert_eq!(
            modules, listed,
            "lib.rs: `pub mod` lines vs the module table"
        );
        assert!(modules.len() >= 12);
    }
}
