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
        let hits = self.cast(data, position, &world, groups);
        let mut counts = std::collections::BTreeMap::new();
        for g in hits.geom.into_iter().flatten() {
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

    /// How far rays look: a little beyond the deepest reading (distance along an unnormalised
    /// ray is z-depth, and the corner rays are about 1.4 times longer).
    fn cutoff(&self) -> f64 {
        self.camera.max_depth * 1.5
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
        let hits = self.cast(data, position, &world, groups);
        self.shade(data, &world, &hits, rng)
    }

    /// The frame by `mj_multiRay` over every pixel: the straightforward way, kept as the
    /// reference the faster [`RayTable::render`] is tested against.
    pub fn render_reference(
        &self,
        data: &mut super::world::Data,
        position: [f64; 3],
        rotation: [f64; 9],
        groups: &[u8; 6],
        rng: &mut Rng,
    ) -> Frame {
        let world = self.world_rays(&rotation);
        let mut normal = vec![[0.0; 3]; world.len()];
        let (geom, distance) = data.multi_ray(
            &position,
            &world,
            Some(groups),
            true,
            None,
            self.cutoff(),
            Some(&mut normal),
        );
        self.shade(
            data,
            &world,
            &Hits {
                geom,
                distance,
                normal,
            },
            rng,
        )
    }

    /// What each ray meets: the same hits as `mj_multiRay`, bit for bit, in about half the
    /// time. `mj_multiRay` tests every geom against every ray, while a camera ray can only
    /// meet the few geoms whose bounding boxes reach into its part of the view. The image is
    /// cut into 16 x 16 pixel tiles, each tile's frustum culls the geoms, and each pixel's ray
    /// tries the survivors nearest first (see [`nearest_hit`]) through MuJoCo's own
    /// intersection routines (`mju_rayGeom`, `mj_rayMesh`), so hits and depths are MuJoCo's.
    fn cast(
        &self,
        data: &mut super::world::Data,
        position: [f64; 3],
        world: &[[f64; 3]],
        groups: &[u8; 6],
    ) -> Hits {
        let (w, h) = (self.camera.width, self.camera.height);
        let mut hits = Hits {
            geom: vec![None; w * h],
            distance: vec![0.0; w * h],
            normal: vec![[0.0; 3]; w * h],
        };
        let mut candidates = visible_geoms(data, groups, self.cutoff(), &position);
        // Nearest first, so that the nearest hit so far prunes the geoms behind it.
        candidates.sort_by(|a, b| a.nearest(&position).total_cmp(&b.nearest(&position)));
        let mut survivors = Vec::with_capacity(candidates.len());
        for tile_v in (0..h).step_by(TILE) {
            for tile_u in (0..w).step_by(TILE) {
                let (u1, v1) = ((tile_u + TILE).min(w) - 1, (tile_v + TILE).min(h) - 1);
                let corners = [
                    world[tile_v * w + tile_u],
                    world[tile_v * w + u1],
                    world[v1 * w + u1],
                    world[v1 * w + tile_u],
                ];
                let planes = frustum_planes(&corners);
                survivors.clear();
                survivors.extend(candidates.iter().filter(|g| g.may_meet(&planes, &position)));
                for i in (tile_v..=v1).flat_map(|v| (tile_u..=u1).map(move |u| v * w + u)) {
                    if let Some((geom, distance, normal)) =
                        nearest_hit(data, &survivors, &position, &world[i])
                    {
                        hits.geom[i] = Some(geom);
                        hits.distance[i] = distance;
                        hits.normal[i] = normal;
                    }
                }
            }
        }
        hits
    }

    /// Colour and depth from the hits: the geom's RGBA shaded by the angle to the camera,
    /// depth from the distance along the ray, then the sensor's dropout.
    fn shade(&self, data: &super::world::Data, world: &[[f64; 3]], hits: &Hits, rng: &mut Rng) -> Frame {
        let (geoms, distances, normals) = (&hits.geom, &hits.distance, &hits.normal);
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

/// What each pixel's ray meets: the geom, the distance along the ray (z-depth) and the
/// surface normal.
#[derive(Debug, Clone)]
struct Hits {
    geom: Vec<Option<usize>>,
    distance: Vec<f64>,
    normal: Vec<[f64; 3]>,
}

/// The nearest of `geoms` (sorted nearest first) that `ray` meets: its id, the distance and the
/// normal. A geom whose bounding box the ray misses, or enters only beyond the nearest hit so
/// far, is not tried; ties go to the lower geom id, as in `mj_multiRay`'s id order.
fn nearest_hit(
    data: &mut super::world::Data,
    geoms: &[&VisibleGeom],
    origin: &[f64; 3],
    ray: &[f64; 3],
) -> Option<(usize, f64, [f64; 3])> {
    let mut best: Option<(usize, f64, [f64; 3])> = None;
    for g in geoms {
        let limit = best.map_or(f64::INFINITY, |b| b.1);
        if !g.box_entry(origin, ray).is_some_and(|entry| entry <= limit) {
            continue;
        }
        let mut normal = [0.0; 3];
        let d = g.intersect(data, origin, ray, &mut normal);
        let nearer = match best {
            None => true,
            Some((id, distance, _)) => d < distance || (d == distance && g.id < id),
        };
        if d >= 0.0 && nearer {
            best = Some((g.id, d, normal));
        }
    }
    best
}

/// Pixels per side of a culling tile.
const TILE: usize = 16;

/// A geom the camera may see, with what the culling and the intersection need.
#[derive(Debug, Clone)]
struct VisibleGeom {
    id: usize,
    kind: mujoco_rs::wrappers::MjtGeomBase,
    centre: [f64; 3],
    /// Bounding-sphere radius; infinite for planes.
    radius: f64,
    /// Half extents of a box around the geom in its own frame (centred at `box_centre`), which
    /// culls long flat slabs far better than their bounding spheres do.
    half_extents: Option<[f64; 3]>,
    box_centre: [f64; 3],
    size: [f64; 3],
    rotation: [f64; 9],
}

impl VisibleGeom {
    /// A lower bound on the distance from `origin` to the geom (0 for planes).
    fn nearest(&self, origin: &[f64; 3]) -> f64 {
        if !self.radius.is_finite() {
            return f64::INFINITY;
        }
        let c = &self.centre;
        let d = ((c[0] - origin[0]).powi(2) + (c[1] - origin[1]).powi(2) + (c[2] - origin[2]).powi(2)).sqrt();
        (d - self.radius).max(0.0)
    }

    /// Whether the geom's bounding sphere reaches inside the tile's frustum.
    fn may_meet(&self, planes: &[[f64; 3]; 4], origin: &[f64; 3]) -> bool {
        if !self.radius.is_finite() {
            return true;
        }
        let c = [
            self.centre[0] - origin[0],
            self.centre[1] - origin[1],
            self.centre[2] - origin[2],
        ];
        planes
            .iter()
            .all(|n| n[0] * c[0] + n[1] * c[1] + n[2] * c[2] >= -self.radius)
    }

    /// Where the ray enters the geom's bounding box (slightly enlarged, so that a ray that
    /// grazes the geom itself is never culled), in units of the ray: `None` if it misses,
    /// `Some(0)` for a geom without a box.
    fn box_entry(&self, pnt: &[f64; 3], vec: &[f64; 3]) -> Option<f64> {
        let Some(h) = self.half_extents else {
            return Some(0.0);
        };
        let r = &self.rotation;
        let d = [
            pnt[0] - self.box_centre[0],
            pnt[1] - self.box_centre[1],
            pnt[2] - self.box_centre[2],
        ];
        // The ray in the box's frame: rotate by R^T (R row-major, its columns the box axes).
        let o = [
            r[0] * d[0] + r[3] * d[1] + r[6] * d[2],
            r[1] * d[0] + r[4] * d[1] + r[7] * d[2],
            r[2] * d[0] + r[5] * d[1] + r[8] * d[2],
        ];
        let v = [
            r[0] * vec[0] + r[3] * vec[1] + r[6] * vec[2],
            r[1] * vec[0] + r[4] * vec[1] + r[7] * vec[2],
            r[2] * vec[0] + r[5] * vec[1] + r[8] * vec[2],
        ];
        let (mut near, mut far) = (0.0f64, f64::INFINITY);
        for k in 0..3 {
            let half = h[k] * (1.0 + 1e-6) + 1e-6;
            if v[k].abs() < 1e-12 {
                if o[k].abs() > half {
                    return None;
                }
                continue;
            }
            let (a, b) = ((-half - o[k]) / v[k], (half - o[k]) / v[k]);
            near = near.max(a.min(b));
            far = far.min(a.max(b));
            if near > far {
                return None;
            }
        }
        Some(near)
    }

    /// Distance along the (unnormalised) ray to the geom, or a negative number for a miss.
    fn intersect(
        &self,
        data: &mut super::world::Data,
        pnt: &[f64; 3],
        vec: &[f64; 3],
        normal: &mut [f64; 3],
    ) -> f64 {
        use mujoco_rs::wrappers::MjtGeomBase;
        match self.kind {
            MjtGeomBase::mjGEOM_MESH => data.ray_mesh(self.id, pnt, vec, Some(normal)),
            kind => mujoco_rs::wrappers::fun::mju_ray_geom(
                &self.centre,
                &self.rotation,
                &self.size,
                pnt,
                vec,
                kind,
                Some(normal),
            ),
        }
    }
}

/// The geoms in the visible groups, within `cutoff` of the camera.
fn visible_geoms(
    data: &super::world::Data,
    groups: &[u8; 6],
    cutoff: f64,
    origin: &[f64; 3],
) -> Vec<VisibleGeom> {
    use mujoco_rs::wrappers::MjtGeomBase;
    let model = data.model();
    let types = model.geom_type();
    let group = model.geom_group();
    let size = model.geom_size();
    let rbound = model.geom_rbound();
    let xpos = data.geom_xpos();
    let xmat = data.geom_xmat();
    let rgba = model.geom_rgba();
    let aabb = model.geom_aabb();
    let mut out = Vec::new();
    for id in 0..types.len() {
        let visible = usize::try_from(group[id])
            .ok()
            .and_then(|g| groups.get(g))
            .is_some_and(|&on| on != 0);
        // Fully transparent geoms are not drawn (MuJoCo's ray functions skip them too).
        if !visible || rgba[id][3] == 0.0 {
            continue;
        }
        let kind = types[id];
        let supported = matches!(
            kind,
            MjtGeomBase::mjGEOM_PLANE
                | MjtGeomBase::mjGEOM_SPHERE
                | MjtGeomBase::mjGEOM_CAPSULE
                | MjtGeomBase::mjGEOM_ELLIPSOID
                | MjtGeomBase::mjGEOM_CYLINDER
                | MjtGeomBase::mjGEOM_BOX
                | MjtGeomBase::mjGEOM_MESH
        );
        if !supported {
            continue;
        }
        let radius = if kind == MjtGeomBase::mjGEOM_PLANE {
            f64::INFINITY
        } else {
            rbound[id]
        };
        let c = xpos[id];
        let distance =
            ((c[0] - origin[0]).powi(2) + (c[1] - origin[1]).powi(2) + (c[2] - origin[2]).powi(2)).sqrt();
        if radius.is_finite() && distance - radius > cutoff {
            continue;
        }
        let r = xmat[id];
        let sz = size[id];
        let (half_extents, offset) = match kind {
            MjtGeomBase::mjGEOM_BOX => (Some(sz), [0.0; 3]),
            MjtGeomBase::mjGEOM_CYLINDER => (Some([sz[0], sz[0], sz[1]]), [0.0; 3]),
            // A mesh's bounding box in its own frame.
            MjtGeomBase::mjGEOM_MESH => {
                let [ax, ay, az, hx, hy, hz] = aabb[id];
                (Some([hx, hy, hz]), [ax, ay, az])
            }
            _ => (None, [0.0; 3]),
        };
        let box_centre = [
            c[0] + r[0] * offset[0] + r[1] * offset[1] + r[2] * offset[2],
            c[1] + r[3] * offset[0] + r[4] * offset[1] + r[5] * offset[2],
            c[2] + r[6] * offset[0] + r[7] * offset[1] + r[8] * offset[2],
        ];
        out.push(VisibleGeom {
            id,
            kind,
            centre: c,
            radius,
            half_extents,
            box_centre,
            size: sz,
            rotation: r,
        });
    }
    out
}

/// Inward normals of the four side planes of the frustum through the camera origin and the
/// tile's corner rays (in order around the tile).
fn frustum_planes(corners: &[[f64; 3]; 4]) -> [[f64; 3]; 4] {
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let centre = [
        corners.iter().map(|c| c[0]).sum::<f64>() / 4.0,
        corners.iter().map(|c| c[1]).sum::<f64>() / 4.0,
        corners.iter().map(|c| c[2]).sum::<f64>() / 4.0,
    ];
    std::array::from_fn(|k| {
        let n = cross(corners[k], corners[(k + 1) % 4]);
        let length = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt().max(1e-300);
        let mut n = [n[0] / length, n[1] / length, n[2] / length];
        // Point the normal toward the tile's centre ray, whichever way the corners wind.
        if n[0] * centre[0] + n[1] * centre[1] + n[2] * centre[2] < 0.0 {
            n = [-n[0], -n[1], -n[2]];
        }
        n
    })
}
