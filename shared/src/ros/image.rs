//! Pixels out of `sensor_msgs/Image`: colour as packed RGB, depth in Saner's 0.1 mm units,
//! and the size checks every image from outside needs first.
//!
//! Depth: Saner keeps u16 in 0.1 mm units, the RealSense driver publishes 16UC1 in
//! millimetres (or 32FC1 in metres). Writing divides by 10 with rounding (0 stays 0, "no
//! reading"); reading multiplies by 10. A millimetre value beyond what 0.1 mm units can hold
//! (more than 6554 mm) reads as 0, no reading; 6554 mm itself saturates at 65535.

use crate::ros::sensor_msgs::Image;

/// Why an image's bytes are not pixels Saner can use.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ImageError {
    #[error("encoding {encoding:?} is not one of {accepted}")]
    Encoding {
        encoding: String,
        accepted: &'static str,
    },
    #[error("{layout} needs {expected}, the message has {actual} bytes of data")]
    Size {
        /// Size, encoding and row step, e.g. `640 x 480 rgb8 with step 1920`.
        layout: String,
        expected: String,
        actual: usize,
    },
}

/// The colour encodings [`rgb_pixels`] reads.
pub const COLOR_ENCODINGS: &str = "rgb8, bgr8";
/// The depth encodings [`depth_units`] reads.
pub const DEPTH_ENCODINGS: &str = "16UC1 (mm), 32FC1 (m)";

/// Saner depth units (0.1 mm) to the driver's millimetres, rounding half up.
pub fn units_to_mm(units: u16) -> u16 {
    // (65535 + 5) / 10 = 6554 fits.
    ((u32::from(units) + 5) / 10) as u16
}

/// The driver's millimetres to Saner depth units; beyond 6554 mm there is no such unit value,
/// so it reads as 0 (no reading).
pub fn mm_to_units(mm: u16) -> u16 {
    if mm > 6554 {
        0
    } else {
        (u32::from(mm) * 10).min(u32::from(u16::MAX)) as u16
    }
}

/// Metres (32FC1) to Saner depth units; NaN, infinities, non-positive values and ranges past
/// 6.5535 m read as 0, no reading.
pub fn metres_to_units(m: f32) -> u16 {
    if !m.is_finite() || m <= 0.0 {
        return 0;
    }
    let units = (f64::from(m) * 10_000.0).round();
    if units > f64::from(u16::MAX) {
        0
    } else {
        units as u16
    }
}

/// Rows of `bytes_per_pixel`-byte pixels without the padding `step` may add, after checking
/// that width, height, step and the data's length agree.
pub fn packed_rows(image: &Image, bytes_per_pixel: usize) -> Result<Vec<u8>, ImageError> {
    let (w, h, step) = (image.width as usize, image.height as usize, image.step as usize);
    let row = w.checked_mul(bytes_per_pixel);
    let total = step.checked_mul(h);
    let size_error = |expected: String| ImageError::Size {
        layout: format!(
            "{} x {} {} with step {}",
            image.width, image.height, image.encoding, image.step
        ),
        expected,
        actual: image.data.len(),
    };
    let (Some(row), Some(total)) = (row, total) else {
        return Err(size_error("more bytes than this machine can address".into()));
    };
    if w == 0 || h == 0 {
        return Err(size_error("at least one pixel".into()));
    }
    if step < row {
        return Err(size_error(format!("a step of at least {row} bytes")));
    }
    if image.data.len() != total {
        return Err(size_error(format!("{total} bytes")));
    }
    if step == row {
        return Ok(image.data.clone());
    }
    Ok(image
        .data
        .chunks_exact(step)
        .flat_map(|r| r.get(..row).unwrap_or_default())
        .copied()
        .collect())
}

/// A colour image as packed RGB, row-major.
pub fn rgb_pixels(image: &Image) -> Result<Vec<u8>, ImageError> {
    match image.encoding.as_str() {
        "rgb8" => packed_rows(image, 3),
        "bgr8" => {
            let mut rgb = packed_rows(image, 3)?;
            for px in rgb.chunks_exact_mut(3) {
                px.swap(0, 2);
            }
            Ok(rgb)
        }
        other => Err(ImageError::Encoding {
            encoding: other.to_owned(),
            accepted: COLOR_ENCODINGS,
        }),
    }
}

/// A depth image in Saner's 0.1 mm units, 0 for no reading.
pub fn depth_units(image: &Image) -> Result<Vec<u16>, ImageError> {
    let big = image.is_bigendian != 0;
    match image.encoding.as_str() {
        "16UC1" => {
            let bytes = packed_rows(image, 2)?;
            Ok(bytes
                .chunks_exact(2)
                .map(|b| {
                    let mm = if big {
                        u16::from_be_bytes([b[0], b[1]])
                    } else {
                        u16::from_le_bytes([b[0], b[1]])
                    };
                    mm_to_units(mm)
                })
                .collect())
        }
        "32FC1" => {
            let bytes = packed_rows(image, 4)?;
            Ok(bytes
                .chunks_exact(4)
                .map(|b| {
                    let raw = [b[0], b[1], b[2], b[3]];
                    let m = if big {
                        f32::from_be_bytes(raw)
                    } else {
                        f32::from_le_bytes(raw)
                    };
                    metres_to_units(m)
                })
                .collect())
        }
        other => Err(ImageError::Encoding {
            encoding: other.to_owned(),
            accepted: DEPTH_ENCODINGS,
        }),
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn image(encoding: &str, width: u32, height: u32, step: u32, data: Vec<u8>) -> Image {
        Image {
            width,
            height,
            step,
            encoding: encoding.into(),
            data,
            ..Image::default()
        }
    }

    #[test]
    fn padded_rows_lose_their_padding_and_bgr_is_swapped() {
        let bgr = image("bgr8", 1, 2, 4, vec![1, 2, 3, 99, 4, 5, 6, 99]);
        assert_eq!(rgb_pixels(&bgr).unwrap(), vec![3, 2, 1, 6, 5, 4]);
    }

    #[test]
    fn depth_in_millimetres_and_metres_becomes_tenths_of_a_millimetre() {
        let mm = image(
            "16UC1",
            3,
            1,
            6,
            [1000u16, 0, 7000].iter().flat_map(|v| v.to_le_bytes()).collect(),
        );
        assert_eq!(depth_units(&mm).unwrap(), vec![10_000, 0, 0]);
        let mut be = image("16UC1", 1, 1, 2, 1000u16.to_be_bytes().to_vec());
        be.is_bigendian = 1;
        assert_eq!(depth_units(&be).unwrap(), vec![10_000]);
        let m = image(
            "32FC1",
            2,
            1,
            8,
            [0.5f32, f32::NAN].iter().flat_map(|v| v.to_le_bytes()).collect(),
        );
        assert_eq!(depth_units(&m).unwrap(), vec![5_000, 0]);
    }

    #[test]
    fn a_wrong_encoding_or_size_is_an_error() {
        let e = rgb_pixels(&image("yuv422", 1, 1, 2, vec![0, 0])).unwrap_err();
        assert!(matches!(e, ImageError::Encoding { .. }), "{e}");
        for bad in [
            image("rgb8", 2, 2, 6, vec![0; 11]),
            image("rgb8", 2, 2, 5, vec![0; 10]),
            image("rgb8", 0, 2, 6, vec![]),
            image("rgb8", u32::MAX, u32::MAX, u32::MAX, vec![]),
        ] {
            let e = rgb_pixels(&bad).unwrap_err();
            assert!(matches!(e, ImageError::Size { .. }), "{e}");
        }
    }

    #[test]
    fn depth_unit_conversions_round_trip_within_half_a_millimetre() {
        assert_eq!(units_to_mm(0), 0);
        assert_eq!(units_to_mm(4), 0);
        assert_eq!(units_to_mm(5), 1);
        assert_eq!(units_to_mm(12_345), 1235);
        assert_eq!(units_to_mm(u16::MAX), 6554);
        assert_eq!(mm_to_units(1235), 12_350);
        assert_eq!(mm_to_units(6554), u16::MAX);
        assert_eq!(mm_to_units(6555), 0);
        assert_eq!(metres_to_units(1.2345), 12_345);
        assert_eq!(metres_to_units(f32::NAN), 0);
        assert_eq!(metres_to_units(-1.0), 0);
        assert_eq!(metres_to_units(7.0), 0);
        for units in 0..=u16::MAX {
            let back = mm_to_units(units_to_mm(units));
            assert!(back.abs_diff(units) <= 5, "{units} -> {back}");
        }
    }
}
