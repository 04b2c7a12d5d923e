//! The head camera in the simulation: MuJoCo ray casting (`mj_multiRay`) from the colour
//! optical frame, one ray per pixel, so no display or GPU is needed and a frame depends only
//! on the physics state and the seed.
//!
//! The image is the D435i's colour stream with depth aligned to it, as the Stretch driver
//! publishes them: 640 x 480 in the sensor's own landscape layout (the camera is mounted
//! sideways, so the sensor's +x points down in the world), depth along the optical axis in
//! 0.1 mm units with 0 for no reading. Colour is the hit geom's RGBA, shaded by the angle to
//! the camera so edges and faces read apart, as they do in a real image.

use saner_shared::camera::{DEPTH_UNITS_PER_METRE, Intrinsics};
use saner_shared::rng::Rng;

/// Image size and intrinsics, and the depth sensor's imperfections.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraModel {
    pub width: usize,
    pub height: usize,
    pub intrinsics: Intrinsics,
    /// Probability that a pixel reads no depth, as the D435's stereo matching loses texture-
    /// less or oblique surfaces (about a third of the pixels in the real sample frame).
    pub depth_dropout: f32,
    /// The farthest depth the sensor reports, m.
    pub max_depth: f64,
}

impl CameraModel {
    /// The Stretch head D435i at full resolution (intrinsics of the real sample frame).
    pub fn stretch_head() -> Self {
        Self {
            width: 640,
            height: 480,
            intrinsics: saner_shared::camera::STRETCH_HEAD_INTRINSICS,
            depth_dropout: 0.0,
            max_depth: 6.0,
        }
    }

    /// The same field of view at `width / full width` of the resolution.
    pub fn scaled(&self, width: usize) -> Self {
        let s = width as f32 / self.width as f32;
        let k = self.intrinsics;
        Self {
            width,
            height: (self.height as f32 * s).round() as usize,
            intrinsics: Intrinsics {
                fx: k.fx * s,
                fy: k.fy * s,
                cx: k.cx * s,
                cy: k.cy * s,
            },
            ..self.clone()
        }
    }
}

/// One rendered frame in the sensor layout.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub rgb: Vec<u8>,
    pub depth: Vec<u16>,
}

/// Precomputed ray directions in the camera frame: `((u - cx) / fx, (v - cy) / fy, 1)`, the
/// same pixel convention the cloud pipeline unprojects with, so that the distance MuJoCo
/// returns along an unnormalised ray is the z-depth itself.
#[derive(Debug, Clone)]
pub struct RayTable {
    camera: CameraModel,
    directions: Vec<[f64; 3]>,
}

impl RayTable {
    pub fn new(camera: &CameraModel) -> Self {
        let k = camera.intrinsics;
        let mut directions = Vec::with_capacity(camera.width * camera.height);
        for v in 0..camera.height {
            for u in 0..camera.width {
                directions.push([
                    f64::from((u as f32 - k.cx) / k.fx),
                    f64::from((v as f32 - k.cy) / k.fy),
                    1.0,
                ]);
            }
        }
        Self {
            camera: camera.clone(),
            directions,
        }
    }

    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// Pixels per geom id seen from the camera pose (see [`RayTable::render`]).
    pub fn geom_counts(
        &self,
        data: &mut super::world::Data,
        position: [f64; 3],
        rotation: [f64; 9],
        groups: &[u8; 6],
    ) -> std::collections::BTreeMap<usize, usize> {
        let world = self.world_rays(&rotation);
        let cutoff = self.camera.max_depth * 1.5;
        let (geoms, _) = data.multi_ray(&position, &world, Some(groups), true, None, cutoff, None);
        let mut counts = std::collections::BTreeMap::new();
        for g in geoms.into_iter().flatten() {
            *counts.entry(g).or_insert(0) += 1;
        }
        counts
    }

    fn world_rays(&self, r: &[f64; 9]) -> Vec<[f64; 3]> {
        self.directions
            .iter()
            .map(|d| {
                [
                    r[0] * d[0] + r[1] * d[1] + r[2] * d[2],
                    r[3] * d[0] + r[4] * d[1] + r[5] * d[2],
                    r[6] * d[0] + r[7] * d[1] + r[8] * d[2],
                ]
            })
            .collect()
    }

    /// Render from a camera at `position` with rotation `rotation` (row-major, columns the
    /// optical frame's axes in the world), seeing only the geom groups in `groups`.
    pub fn render(
        &self,
        data: &mut super::world::Data,
        position: [f64; 3],
        rotation: [f64; 9],
        groups: &[u8; 6],
        rng: &mut Rng,
    ) -> Frame {
        let world = self.world_rays(&rotation);
        let mut normals = vec![[0.0; 3]; world.len()];
        // Rays are cut off a little beyond the deepest reading (distance along an
        // unnormalised ray is z-depth, and the corner rays are about 1.4 times longer).
        let cutoff = self.camera.max_depth * 1.5;
        let (geoms, distances) = data.multi_ray(
            &position,
            &world,
            Some(groups),
            true,
            None,
            cutoff,
            Some(&mut normals),
        );
        let model = data.model();
        let geom_rgba = model.geom_rgba();
        let geom_matid = model.geom_matid();
        let mat_rgba = model.mat_rgba();
        let pixels = world.len();
        let mut rgb = vec![0u8; pixels * 3];
        let mut depth = vec![0u16; pixels];
        let max_units = self.camera.max_depth * f64::from(DEPTH_UNITS_PER_METRE);
        for i in 0..pixels {
            let Some(geom) = geoms[i] else {
                continue;
            };
            let base = match geom_matid.get(geom).copied() {
                Some(mat) if mat >= 0 => mat_rgba.get(mat as usize).copied(),
                _ => geom_rgba.get(geom).copied(),
            }
            .unwrap_or([0.5, 0.5, 0.5, 1.0]);
            let d = world[i];
            let length = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let n = normals[i];
            let facing = ((n[0] * d[0] + n[1] * d[1] + n[2] * d[2]) / length).abs();
            let shade = (0.45 + 0.55 * facing) as f32;
            for c in 0..3 {
                rgb[i * 3 + c] = (base[c] * shade * 255.0).round().clamp(0.0, 255.0) as u8;
            }
            let units = distances[i] * f64::from(DEPTH_UNITS_PER_METRE);
            if distances[i] > 0.0 && units <= max_units {
                depth[i] = units.round() as u16;
            }
        }
        if self.camera.depth_dropout > 0.0 {
            for d in &mut depth {
                if rng.bernoulli(self.camera.depth_dropout) {
                    *d = 0;
                }
            }
        }
        Frame { rgb, depth }
    }
}
