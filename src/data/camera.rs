//! Lifting pixel detections to 3-D points: a row may give a detection as pixel
//! centre `u`, `v` and `depth` (metres along the optical axis) instead of `x, y, z`.
//! With the pinhole intrinsics (fx, fy, cx, cy) the point in the camera frame is
//! ((u − cx)·d/fx, (v − cy)·d/fy, d), and an optional camera-to-world transform
//! (translation + quaternion x, y, z, w, as tf2 publishes it) moves it to the
//! world frame.

use anyhow::{Result, bail};
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

/// The `[camera]` section of the config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Camera origin in the world frame, metres.
    #[serde(default)]
    pub translation: [f64; 3],
    /// Camera orientation in the world frame, quaternion [x, y, z, w].
    #[serde(default = "identity")]
    pub rotation: [f64; 4],
}

pub(crate) fn identity() -> [f64; 4] {
    [0.0, 0.0, 0.0, 1.0]
}

/// A validated camera, ready to lift detections.
#[derive(Debug, Clone)]
pub struct Camera {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    to_world: Isometry3<f64>,
}

impl Camera {
    pub fn new(c: &CameraConfig) -> Result<Self> {
        for (key, v) in [("camera.fx", c.fx), ("camera.fy", c.fy)] {
            if !(v.is_finite() && v > 0.0) {
                bail!("{key} = {v} is out of range: expected a positive focal length in pixels");
            }
        }
        for (key, v) in [("camera.cx", c.cx), ("camera.cy", c.cy)] {
            if !v.is_finite() {
                bail!("{key} = {v}: expected a finite principal point in pixels");
            }
        }
        Ok(Self {
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            to_world: rigid("camera", c.translation, c.rotation)?,
        })
    }

    /// The 3-D point of pixel (u, v) at `depth` metres, in the world frame.
    pub fn lift(&self, u: f64, v: f64, depth: f64) -> [f32; 3] {
        let p = Point3::new(
            (u - self.cx) * depth / self.fx,
            (v - self.cy) * depth / self.fy,
            depth,
        );
        let w = self.to_world * p;
        [w.x as f32, w.y as f32, w.z as f32]
    }
}

/// The rigid transform of a `translation` (metres) and a `rotation`
/// (quaternion x, y, z, w, as tf2 publishes it; normalised here), checked and
/// named by the config `section` they come from.
pub fn rigid(section: &str, translation: [f64; 3], rotation: [f64; 4]) -> Result<Isometry3<f64>> {
    if translation.iter().any(|v| !v.is_finite()) {
        bail!("{section}.translation = {translation:?}: expected three finite numbers");
    }
    let [x, y, z, w] = rotation;
    let q = Quaternion::new(w, x, y, z);
    if !(q.norm().is_finite() && q.norm() > 1e-9) {
        bail!("{section}.rotation = {rotation:?}: expected a non-zero quaternion [x, y, z, w]");
    }
    let [tx, ty, tz] = translation;
    Ok(Isometry3::from_parts(
        Translation3::new(tx, ty, tz),
        UnitQuaternion::from_quaternion(q),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera(translation: [f64; 3], rotation: [f64; 4]) -> Camera {
        Camera::new(&CameraConfig {
            fx: 500.0,
            fy: 400.0,
            cx: 320.0,
            cy: 240.0,
            translation,
            rotation,
        })
        .unwrap()
    }

    fn close(a: [f32; 3], b: [f32; 3]) {
        assert!(
            a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-6),
            "{a:?} vs {b:?}"
        );
    }

    #[test]
    fn pinhole_by_hand() {
        let c = camera([0.0; 3], identity());
        // The principal point lies on the optical axis.
        close(c.lift(320.0, 240.0, 2.0), [0.0, 0.0, 2.0]);
        // 100 px right at 2 m with fx = 500: x = 100·2/500 = 0.4; 40 px down, fy = 400: y = 0.2.
        close(c.lift(420.0, 280.0, 2.0), [0.4, 0.2, 2.0]);
    }

    #[test]
    fn rotated_and_translated_camera_by_hand() {
        // 90° about z: (x, y, z) -> (−y, x, z); then + (1, 2, 3).
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let c = camera([1.0, 2.0, 3.0], [0.0, 0.0, h, h]);
        // Camera-frame point (0.4, 0.2, 2.0) -> rotated (−0.2, 0.4, 2.0) -> (0.8, 2.4, 5.0).
        close(c.lift(420.0, 280.0, 2.0), [0.8, 2.4, 5.0]);
        // 180° about x: (x, y, z) -> (x, −y, −z).
        let c = camera([0.0; 3], [1.0, 0.0, 0.0, 0.0]);
        close(c.lift(420.0, 280.0, 2.0), [0.4, -0.2, -2.0]);
    }

    #[test]
    fn bad_intrinsics_name_the_key() {
        let mut cfg = CameraConfig {
            fx: 0.0,
            fy: 1.0,
            cx: 0.0,
            cy: 0.0,
            translation: [0.0; 3],
            rotation: identity(),
        };
        assert!(
            Camera::new(&cfg)
                .unwrap_err()
                .to_string()
                .contains("camera.fx")
        );
        cfg.fx = 1.0;
        cfg.rotation = [0.0; 4];
        assert!(
            Camera::new(&cfg)
                .unwrap_err()
                .to_string()
                .contains("camera.rotation")
        );
    }
}
