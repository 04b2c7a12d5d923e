//! The head camera: intrinsics, image orientation and RGB-D unprojection.
//!
//! The Stretch's D435i is mounted sideways. Its intrinsics K describe the sensor's landscape
//! image (640 x 480), but the original system stores every image rotated 90 degrees clockwise
//! to upright portrait (640 rows x 480 columns) and keeps K unchanged
//! (`np.rot90(np.fliplr(np.flipud(img)))` in home-robot's `stretch_ros.get_images`). An
//! [`RgbdImage`] says which of the two layouts it holds, and unprojection maps each stored pixel
//! back to its sensor pixel, so both layouts give the same cloud.

use crate::geometry::Pose;

/// Depth images store distance along the optical axis in units of 0.1 mm: the original
/// system's `(depth_m * 10000) as u16`. Zero means no reading.
pub const DEPTH_UNITS_PER_METRE: f32 = 10_000.0;

/// The Stretch head D435i's colour intrinsics (depth aligned to colour, 640 x 480 landscape),
/// read from the real home-robot sample frame (`data/03-06_13-19-05.h5.small`).
pub const STRETCH_HEAD_INTRINSICS: Intrinsics = Intrinsics {
    fx: 605.20,
    fy: 605.38,
    cx: 316.63,
    cy: 248.59,
};

/// Pinhole intrinsics of the sensor's own (landscape) image, in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
}

impl Intrinsics {
    /// Checked intrinsics: focal lengths finite and positive, principal point finite.
    pub fn new(fx: f32, fy: f32, cx: f32, cy: f32) -> Result<Self, CameraError> {
        Self { fx, fy, cx, cy }.validated()
    }

    /// The same check for intrinsics built as a literal.
    pub fn validated(self) -> Result<Self, CameraError> {
        let Self { fx, fy, cx, cy } = self;
        if ![fx, fy, cx, cy].iter().all(|v| v.is_finite()) {
            return Err(CameraError::IntrinsicsNotFinite);
        }
        if fx <= 0.0 || fy <= 0.0 {
            return Err(CameraError::BadFocalLength { fx, fy });
        }
        Ok(self)
    }

    /// The sensor pixel `(u, v)` of a camera-frame point, or `None` behind the camera.
    pub fn project(&self, p: [f32; 3]) -> Option<[f32; 2]> {
        (p[2] > 0.0).then(|| [self.fx * p[0] / p[2] + self.cx, self.fy * p[1] / p[2] + self.cy])
    }
}

/// How a stored image relates to the sensor's landscape image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ImageOrientation {
    /// As the sensor delivers it; K applies directly.
    #[default]
    Sensor,
    /// Rotated 90 degrees clockwise (the original system's upright portrait); K still refers to
    /// the sensor image.
    RotatedClockwise,
}

/// Why an image or camera model was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    #[error("the intrinsics contain a NaN or infinite value")]
    IntrinsicsNotFinite,
    #[error("focal lengths must be positive (fx {fx}, fy {fy})")]
    BadFocalLength { fx: f32, fy: f32 },
    #[error("the image has no pixels ({width} x {height})")]
    EmptyImage { width: usize, height: usize },
    #[error("the colour image has {actual} bytes, but {width} x {height} RGB needs {expected}")]
    ColourSizeMismatch {
        width: usize,
        height: usize,
        expected: usize,
        actual: usize,
    },
    #[error("the depth image has {actual} pixels, but the colour image is {width} x {height} ({expected})")]
    DepthSizeMismatch {
        width: usize,
        height: usize,
        expected: usize,
        actual: usize,
    },
}

/// A borrowed, aligned RGB-D image pair in row-major order.
#[derive(Debug, Clone, Copy)]
pub struct RgbdImage<'a> {
    width: usize,
    height: usize,
    rgb: &'a [u8],
    depth: &'a [u16],
    orientation: ImageOrientation,
}

impl<'a> RgbdImage<'a> {
    /// `width` and `height` are those of the stored image; `rgb` is packed `RGBRGB...`.
    pub fn new(
        width: usize,
        height: usize,
        rgb: &'a [u8],
        depth: &'a [u16],
        orientation: ImageOrientation,
    ) -> Result<Self, CameraError> {
        let pixels = width
            .checked_mul(height)
            .filter(|&n| n > 0)
            .ok_or(CameraError::EmptyImage { width, height })?;
        if rgb.len() != pixels * 3 {
            return Err(CameraError::ColourSizeMismatch {
                width,
                height,
                expected: pixels * 3,
                actual: rgb.len(),
            });
        }
        if depth.len() != pixels {
            return Err(CameraError::DepthSizeMismatch {
                width,
                height,
                expected: pixels,
                actual: depth.len(),
            });
        }
        Ok(Self {
            width,
            height,
            rgb,
            depth,
            orientation,
        })
    }

    pub fn width(&self) -> usize {
        self.width
    }
    pub fn height(&self) -> usize {
        self.height
    }
    pub fn rgb(&self) -> &'a [u8] {
        self.rgb
    }
    pub fn depth(&self) -> &'a [u16] {
        self.depth
    }
    pub fn orientation(&self) -> ImageOrientation {
        self.orientation
    }
    pub fn pixel_count(&self) -> usize {
        self.width * self.height
    }

    /// The sensor pixel `(u, v)` (column, row of the landscape image) of stored pixel
    /// `(row, col)`.
    #[inline]
    pub fn sensor_pixel(&self, row: usize, col: usize) -> (usize, usize) {
        match self.orientation {
            ImageOrientation::Sensor => (col, row),
            // A clockwise turn sends sensor (u, v) to stored (row u, col H_sensor - 1 - v), and
            // the sensor's height is the stored width.
            ImageOrientation::RotatedClockwise => (row, self.width - 1 - col),
        }
    }
}

/// Rotate a row-major image with `channels` values per pixel 90 degrees clockwise, as the
/// original system does to the head camera's images. The result is `height` wide and `width`
/// tall.
pub fn rotate_clockwise<T: Copy>(data: &[T], width: usize, height: usize, channels: usize) -> Vec<T> {
    assert_eq!(
        data.len(),
        width * height * channels,
        "rotate_clockwise: size mismatch"
    );
    let mut out = Vec::with_capacity(data.len());
    // Output row r is input column r read from the bottom row up.
    for r in 0..width {
        for c in 0..height {
            let src = ((height - 1 - c) * width + r) * channels;
            out.extend_from_slice(&data[src..src + channels]);
        }
    }
    out
}

/// The depth values kept by the crop, in metres: `(min, max]`. The paper crops its working
/// area to 1 m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthRange {
    pub min_m: f32,
    pub max_m: f32,
}

impl Default for DepthRange {
    fn default() -> Self {
        Self {
            min_m: 0.0,
            max_m: 1.0,
        }
    }
}

impl DepthRange {
    /// The range as raw depth units: `(min, max]` becomes `[first, last]` in 0.1 mm steps.
    /// Returns `None` if no positive reading lies in it.
    pub fn as_units(&self) -> Option<(u16, u16)> {
        if !(self.min_m.is_finite() && self.max_m.is_finite()) || self.max_m <= self.min_m {
            return None;
        }
        let first = ((self.min_m.max(0.0) * DEPTH_UNITS_PER_METRE).floor() as i64 + 1).max(1);
        let last = ((self.max_m * DEPTH_UNITS_PER_METRE).floor() as i64).min(i64::from(u16::MAX));
        (first <= last).then_some((first as u16, last as u16))
    }
}

/// Camera-frame points of an image, with each point's stored pixel index and colour.
///
/// Keeping the pixel index lets image-space augmentation (smooth noise) act on the points
/// without building an organised cloud of the whole frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct UnprojectedPixels {
    pub camera_points: Vec<[f32; 3]>,
    pub colors: Vec<[u8; 3]>,
    pub pixels: Vec<u32>,
}

/// Call `visit(pixel, camera_point)` for every stored pixel whose depth lies in `range`, in
/// row-major order of the stored image, with the point in the camera optical frame. Stops at
/// the first error `visit` returns.
///
/// Cost is one multiply per coordinate: the ray factors `(u - cx) / fx` and `(v - cy) / fy`
/// are tabulated once per sensor column and row.
pub fn try_for_each_in_range<E>(
    image: &RgbdImage<'_>,
    k: &Intrinsics,
    range: DepthRange,
    mut visit: impl FnMut(usize, [f32; 3]) -> Result<(), E>,
) -> Result<(), E> {
    let Some((first, last)) = range.as_units() else {
        return Ok(());
    };
    let (sensor_w, sensor_h) = match image.orientation {
        ImageOrientation::Sensor => (image.width, image.height),
        ImageOrientation::RotatedClockwise => (image.height, image.width),
    };
    let scale = 1.0 / DEPTH_UNITS_PER_METRE;
    let ray_x: Vec<f32> = (0..sensor_w).map(|u| (u as f32 - k.cx) / k.fx * scale).collect();
    let ray_y: Vec<f32> = (0..sensor_h).map(|v| (v as f32 - k.cy) / k.fy * scale).collect();
    // Along a stored row one sensor coordinate is fixed and the other steps by one, so each
    // layout walks its ray table in step with the row instead of indexing per pixel.
    for (row, depth_row) in image.depth.chunks_exact(image.width).enumerate() {
        let row_start = row * image.width;
        match image.orientation {
            ImageOrientation::Sensor => {
                let ry = ray_y[row];
                for (col, (&d, &rx)) in depth_row.iter().zip(&ray_x).enumerate() {
                    if d >= first && d <= last {
                        let units = f32::from(d);
                        visit(row_start + col, [rx * units, ry * units, units * scale])?;
                    }
                }
            }
            ImageOrientation::RotatedClockwise => {
                // Stored (row, col) is sensor (u = row, v = sensor height - 1 - col).
                let rx = ray_x[row];
                for (col, (&d, &ry)) in depth_row.iter().zip(ray_y.iter().rev()).enumerate() {
                    if d >= first && d <= last {
                        let units = f32::from(d);
                        visit(row_start + col, [rx * units, ry * units, units * scale])?;
                    }
                }
            }
        }
    }
    Ok(())
}

/// The camera-frame point of the stored pixel `index`, with the arithmetic of
/// [`try_for_each_in_range`] (the same ray factor times the same depth units), so a point
/// computed alone is bit for bit the one the whole-image pass gives. `None` if `index` is
/// outside the image.
pub fn unproject_pixel(image: &RgbdImage<'_>, k: &Intrinsics, index: usize) -> Option<[f32; 3]> {
    let d = *image.depth.get(index)?;
    let (row, col) = (index / image.width, index % image.width);
    let (u, v) = match image.orientation {
        ImageOrientation::Sensor => (col, row),
        // Stored (row, col) is sensor (u = row, v = sensor height - 1 - col); the sensor's
        // height is the stored width.
        ImageOrientation::RotatedClockwise => (row, image.width - 1 - col),
    };
    let scale = 1.0 / DEPTH_UNITS_PER_METRE;
    let rx = (u as f32 - k.cx) / k.fx * scale;
    let ry = (v as f32 - k.cy) / k.fy * scale;
    let units = f32::from(d);
    Some([rx * units, ry * units, units * scale])
}

/// Unproject every pixel whose depth lies in `range` to the camera optical frame (see
/// [`try_for_each_in_range`]), keeping each point's colour and pixel.
pub fn unproject(image: &RgbdImage<'_>, k: &Intrinsics, range: DepthRange) -> UnprojectedPixels {
    let mut out = UnprojectedPixels::default();
    let visited: Result<(), std::convert::Infallible> = try_for_each_in_range(image, k, range, |index, p| {
        out.camera_points.push(p);
        let c = &image.rgb[index * 3..index * 3 + 3];
        out.colors.push([c[0], c[1], c[2]]);
        out.pixels.push(index as u32);
        Ok(())
    });
    let Ok(()) = visited;
    out
}

/// `base <- camera` applied to one point, with the rotation as a plain matrix for speed.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RigidTransform {
    m: [[f32; 3]; 3],
    t: [f32; 3],
}

impl RigidTransform {
    pub(crate) fn new(pose: &Pose) -> Self {
        let r = pose.rotation.to_rotation_matrix();
        let m = r.matrix();
        let t = pose.translation.vector;
        Self {
            m: std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)])),
            t: [t.x, t.y, t.z],
        }
    }

    #[inline]
    pub(crate) fn apply(&self, [x, y, z]: [f32; 3]) -> [f32; 3] {
        let m = &self.m;
        std::array::from_fn(|i| m[i][0] * x + m[i][1] * y + m[i][2] * z + self.t[i])
    }
}

/// Move camera-frame points into the robot base frame with `base <- camera_color_optical_frame`.
pub fn to_base_frame(points: &mut [[f32; 3]], base_from_camera: &Pose) {
    let transform = RigidTransform::new(base_from_camera);
    for p in points {
        *p = transform.apply(*p);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn refuses_bad_intrinsics_and_mismatched_images() {
        assert_eq!(
            Intrinsics::new(0.0, 600.0, 320.0, 240.0),
            Err(CameraError::BadFocalLength { fx: 0.0, fy: 600.0 })
        );
        assert_eq!(
            Intrinsics::new(600.0, f32::NAN, 320.0, 240.0),
            Err(CameraError::IntrinsicsNotFinite)
        );
        let rgb = vec![0u8; 4 * 3 * 3];
        let depth = vec![0u16; 12];
        assert!(RgbdImage::new(4, 3, &rgb, &depth, ImageOrientation::Sensor).is_ok());
        assert!(matches!(
            RgbdImage::new(4, 3, &rgb[..30], &depth, ImageOrientation::Sensor),
            Err(CameraError::ColourSizeMismatch {
                expected: 36,
                actual: 30,
                ..
            })
        ));
        assert!(matches!(
            RgbdImage::new(4, 3, &rgb, &depth[..11], ImageOrientation::Sensor),
            Err(CameraError::DepthSizeMismatch {
                expected: 12,
                actual: 11,
                ..
            })
        ));
        assert!(matches!(
            RgbdImage::new(0, 3, &[], &[], ImageOrientation::Sensor),
            Err(CameraError::EmptyImage { .. })
        ));
    }

    #[test]
    fn rotate_clockwise_matches_numpy() {
        // np.rot90(np.fliplr(np.flipud(a))) of [[1, 2, 3], [4, 5, 6]] is [[4, 1], [5, 2], [6, 3]].
        let a = [1, 2, 3, 4, 5, 6];
        assert_eq!(rotate_clockwise(&a, 3, 2, 1), vec![4, 1, 5, 2, 6, 3]);
    }

    #[test]
    fn depth_range_in_units() {
        assert_eq!(DepthRange::default().as_units(), Some((1, 10_000)));
        assert_eq!(
            DepthRange {
                min_m: 0.5,
                max_m: 0.5
            }
            .as_units(),
            None
        );
        assert_eq!(
            DepthRange {
                min_m: 0.0,
                max_m: 100.0
            }
            .as_units(),
            Some((1, u16::MAX))
        );
    }

    /// A plane `n . p = d` in the camera frame, seen by a camera with K, rendered to depth and
    /// unprojected again: every point must lie on the plane and reproject to its own pixel.
    fn render_plane(k: &Intrinsics, w: usize, h: usize, n: [f32; 3], d: f32) -> Vec<u16> {
        let mut depth = vec![0u16; w * h];
        for v in 0..h {
            for u in 0..w {
                let ray = [(u as f32 - k.cx) / k.fx, (v as f32 - k.cy) / k.fy, 1.0];
                let denom = n[0] * ray[0] + n[1] * ray[1] + n[2] * ray[2];
                if denom.abs() < 1e-6 {
                    continue;
                }
                let z = d / denom;
                if z > 0.0 && z < 6.0 {
                    depth[v * w + u] = (z * DEPTH_UNITS_PER_METRE).round() as u16;
                }
            }
        }
        depth
    }

    proptest! {
        #[test]
        fn unprojection_round_trips_a_projected_plane(
            tilt_x in -0.5f32..0.5, tilt_y in -0.5f32..0.5, dist in 0.3f32..3.0,
        ) {
            let k = Intrinsics::new(60.5, 60.5, 31.6, 24.8).unwrap();
            let (w, h) = (64, 48);
            let n = [tilt_x, tilt_y, 1.0];
            let depth = render_plane(&k, w, h, n, dist);
            let rgb = vec![7u8; w * h * 3];
            let image = RgbdImage::new(w, h, &rgb, &depth, ImageOrientation::Sensor).unwrap();
            let range = DepthRange { min_m: 0.0, max_m: 6.0 };
            let cloud = unproject(&image, &k, range);
            prop_assert!(!cloud.camera_points.is_empty());
            for (p, &pix) in cloud.camera_points.iter().zip(&cloud.pixels) {
                let [u, v] = k.project(*p).unwrap();
                let (pu, pv) = ((pix as usize % w) as f32, (pix as usize / w) as f32);
                prop_assert!((u - pu).abs() < 1e-3 && (v - pv).abs() < 1e-3);
                // Depth is quantised to 0.1 mm, so the plane equation holds to about that.
                let plane = n[0] * p[0] + n[1] * p[1] + n[2] * p[2] - dist;
                prop_assert!(plane.abs() < 2e-4 * 2.0, "off the plane by {}", plane);
            }
        }

        #[test]
        fn both_orientations_give_the_same_cloud(seed in 0u64..1000) {
            let k = Intrinsics::new(50.0, 52.0, 15.3, 11.7).unwrap();
            let (w, h) = (32, 24);
            let mut rng = crate::rng::Rng::seed_from_u64(seed);
            let depth: Vec<u16> = (0..w * h).map(|_| rng.below(12_000) as u16).collect();
            let rgb: Vec<u8> = (0..w * h * 3).map(|_| rng.below(256) as u8).collect();
            let sensor = RgbdImage::new(w, h, &rgb, &depth, ImageOrientation::Sensor).unwrap();
            let rot_depth = rotate_clockwise(&depth, w, h, 1);
            let rot_rgb = rotate_clockwise(&rgb, w, h, 3);
            let stored = RgbdImage::new(h, w, &rot_rgb, &rot_depth, ImageOrientation::RotatedClockwise).unwrap();
            let range = DepthRange::default();
            let a = unproject(&sensor, &k, range);
            let b = unproject(&stored, &k, range);
            let key = |c: &UnprojectedPixels| {
                let mut v: Vec<([u32; 3], [u8; 3])> = c.camera_points.iter().zip(&c.colors)
                    .map(|(p, col)| ([p[0].to_bits(), p[1].to_bits(), p[2].to_bits()], *col)).collect();
                v.sort_unstable();
                v
            };
            prop_assert_eq!(key(&a), key(&b));
        }
    }
}
