//! Backend selection. Models never name a backend: the `Device` built here decides.

#[cfg(feature = "wgpu")]
use std::process::{Command, Stdio};
#[cfg(feature = "wgpu")]
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use burn::tensor::Device;
#[cfg(feature = "wgpu")]
use burn::tensor::{DeviceKind, Tensor};

use crate::config::Backend;

/// The hidden subcommand that tries the GPU in a child process.
pub const PROBE_COMMAND: &str = "__probe-wgpu";

/// A device for `backend`. For wgpu, the adapter is first tried in a child process:
/// a broken driver can crash the whole process (a segfault in the driver, or a panic
/// on burn's device thread that never reaches `main`), and a CLI should say "no
/// usable GPU" instead of dying.
pub fn select(backend: Backend) -> Result<Device> {
    Ok(match backend {
        Backend::Flex => Device::flex(),
        #[allow(deprecated)] // on the design card, kept for comparison (README)
        Backend::Ndarray => Device::ndarray(),
        #[cfg(feature = "wgpu")]
        Backend::Wgpu => {
            probe_wgpu_in_child()?;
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

#[cfg(feature = "wgpu")]
fn probe_wgpu_in_child() -> Result<()> {
    // Set by a caller that has already checked the adapter (saves the child's
    // start-up, seconds on some drivers).
    if std::env::var_os("HOI_WGPU_PROBED").is_some() {
        return Ok(());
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
        return Ok(());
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
    println!("wgpu ok");
    Ok(())
}
