//! Backend selection, the CPU threads and the process's peak memory (what
//! `hoi bench` and a robot's status line report). Models never name a
//! backend: the `Device` built here decides.

#[cfg(feature = "wgpu")]
use std::process::{Command, Stdio};
#[cfg(feature = "wgpu")]
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use burn::tensor::Device;
#[cfg(feature = "wgpu")]
use burn::tensor::{DeviceKind, Tensor};

use serde::{Deserialize, Serialize};

/// The compute backend (`train.device`, `--device`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// burn-flex: pure-Rust CPU backend (the default, chosen by measurement).
    Flex,
    /// burn-ndarray: the older CPU backend, deprecated upstream (a build with `--features ndarray`).
    Ndarray,
    /// burn-wgpu: GPU through Vulkan / Metal / DX12.
    Wgpu,
}

/// The CPU threads this process computes on (`--threads`), set once.
static THREADS: std::sync::OnceLock<usize> = std::sync::OnceLock::new();

/// Sets the CPU threads of this process to `n` (`--threads`): the threads
/// hoi's fused passes split a batch over and the rayon pool burn's CPU
/// backends run on. Before any work; a second call is refused.
pub fn set_threads(n: usize) -> Result<()> {
    if n == 0 {
        bail!("--threads 0: expected at least 1");
    }
    THREADS
        .set(n)
        .map_err(|_| anyhow::anyhow!("the thread count was already set"))?;
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build_global()
        .map_err(|e| anyhow::anyhow!("cannot start {n} threads: {e}"))
}

/// The CPU threads this process computes on: `--threads`, else every core
/// it may use. Asked once: on Linux the answer reads cgroup files, and the
/// tracker asks for every frame.
pub fn threads() -> usize {
    *THREADS.get_or_init(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

/// The hidden subcommand that tries the GPU in a child process.
pub const PROBE_COMMAND: &str = "__probe-wgpu";

/// A device for `backend`. For wgpu, the adapter is first tried in a child process:
/// a broken driver can crash the whole process (a segfault in the driver, or a panic
/// on burn's device thread that never reaches `main`), and a CLI should say "no
/// usable GPU" instead of dying.
pub fn select(backend: Backend) -> Result<Device> {
    Ok(match backend {
        Backend::Flex => Device::flex(),
        #[cfg(feature = "ndarray")]
        #[allow(deprecated)] // on the design card, kept for comparison (README)
        Backend::Ndarray => Device::ndarray(),
        #[cfg(not(feature = "ndarray"))]
        Backend::Ndarray => bail!(
            "this hoi was built without the `ndarray` feature (burn-ndarray is deprecated upstream; --device flex is the CPU backend): rebuild with `cargo build --release --features ndarray` to compare with it"
        ),
        #[cfg(feature = "wgpu")]
        Backend::Wgpu => {
            if let Some(adapter) = probe_wgpu_in_child()? {
                eprintln!("{}", adapter_note(&adapter));
            }
            Device::wgpu(DeviceKind::DefaultDevice)
        }
        #[cfg(not(feature = "wgpu"))]
        Backend::Wgpu => bail!(NO_WGPU),
    })
}

#[cfg(not(feature = "wgpu"))]
const NO_WGPU: &str = "this hoi was built without the `wgpu` feature (cargo build --no-default-features); \
                       rebuild with the default features for --device wgpu, or use --device flex";

#[cfg(not(feature = "wgpu"))]
pub fn probe_wgpu() -> Result<()> {
    bail!(NO_WGPU)
}

/// The line `--device wgpu` prints: which adapter runs the work, and a warning
/// when it is a software one (a CPU rasteriser such as llvmpipe), on which wgpu
/// is many times slower than `--device flex`.
#[cfg(feature = "wgpu")]
fn adapter_note(adapter: &str) -> String {
    const SOFTWARE: [&str; 6] = [
        "llvmpipe",
        "lavapipe",
        "softpipe",
        "swiftshader",
        "microsoft basic render",
        "warp",
    ];
    let lower = adapter.to_lowercase();
    if SOFTWARE.iter().any(|s| lower.contains(s)) {
        format!(
            "--device wgpu: {adapter}, a software adapter that runs on the CPU \
             (expect it to be slower than --device flex; is a GPU driver installed?)"
        )
    } else {
        format!("--device wgpu: {adapter}")
    }
}

/// The probe's verdict: the adapter's name, or `None` when the caller set
/// `HOI_WGPU_PROBED` (it checked already) or the adapter gave no name.
#[cfg(feature = "wgpu")]
fn probe_wgpu_in_child() -> Result<Option<String>> {
    // Set by a caller that has already checked the adapter (saves the child's
    // start-up, seconds on some drivers).
    if std::env::var_os("HOI_WGPU_PROBED").is_some() {
        return Ok(None);
    }
    let exe = std::env::current_exe()?;
    let mut child = Command::new(exe)
        .arg(PROBE_COMMAND)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()?;
    let started = Instant::now();
    let limit = Duration::from_secs(120);
    let status = loop {
        if let Some(status) = child.try_wait()? {
            break status;
        }
        if started.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            bail!(
                "no usable GPU adapter for --device wgpu: the adapter probe did not finish in {}s; use --device flex",
                limit.as_secs()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let output = child.wait_with_output()?;
    if status.success() {
        let stdout = String::from_utf8_lossy(&output.stdout);
        return Ok(stdout
            .lines()
            .find_map(|l| l.strip_prefix(PROBE_OK))
            .map(|name| name.trim().to_string())
            .filter(|name| !name.is_empty()));
    }
    let stderr = String::from_utf8_lossy(&output.stderr);
    let last = stderr
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("")
        .trim();
    let how = match status.code() {
        Some(code) => format!("exited with status {code}"),
        None => {
            #[cfg(unix)]
            {
                use std::os::unix::process::ExitStatusExt;
                format!("was killed by signal {}", status.signal().unwrap_or(0))
            }
            #[cfg(not(unix))]
            {
                "was killed".to_string()
            }
        }
    };
    bail!(
        "no usable GPU adapter for --device wgpu: a test kernel {how}{}. \
         Check the GPU driver (Vulkan, Metal or DX12), or use --device flex",
        if last.is_empty() {
            String::new()
        } else {
            format!(" ({last})")
        }
    )
}

/// Runs in the child: one small kernel on the default wgpu adapter, checked.
#[cfg(feature = "wgpu")]
pub fn probe_wgpu() -> Result<()> {
    let device = Device::wgpu(DeviceKind::DefaultDevice);
    let a = Tensor::<2>::from_floats([[1.0, 2.0], [3.0, 4.0]], &device);
    let v = a
        .clone()
        .matmul(a)
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    if v != [7.0, 10.0, 15.0, 22.0] {
        bail!("the GPU computed a wrong matmul: {v:?}");
    }
    let name = device.identity().map(|i| i.name).unwrap_or_default();
    println!("{PROBE_OK}{name}");
    Ok(())
}

/// What the probe prints before the adapter's name when the kernel was right.
#[cfg(feature = "wgpu")]
const PROBE_OK: &str = "wgpu ok: ";

/// Peak resident set size of this process (Linux `VmHWM`), in MB.
pub fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

#[cfg(all(test, feature = "wgpu"))]
mod tests {
    use super::adapter_note;

    #[test]
    fn a_software_adapter_is_named_and_warned_about() {
        let cpu = adapter_note("llvmpipe (LLVM 15.0.6, 256 bits)");
        assert!(
            cpu.contains("llvmpipe (LLVM 15.0.6, 256 bits)") && cpu.contains("software adapter")
        );
        let gpu = adapter_note("NVIDIA GeForce RTX 4090");
        assert_eq!(gpu, "--device wgpu: NVIDIA GeForce RTX 4090");
    }
}
