//! The real robot's compressed images, as image_transport publishes them beside the raw ones
//! (`<topic>/compressed`, `<topic>/compressedDepth`): decoded into the raw `Image` the rest of
//! the reader takes.
//!
//! - Colour, `sensor_msgs/CompressedImage` with `format` `jpeg` or `png`, or image_transport's
//!   `rgb8; jpeg compressed bgr8` form. The codec is read from the data's own signature and
//!   must agree with the format's word. JPEG and PNG store true RGB (OpenCV turns a BGR image
//!   around as it encodes), so the decoded pixels are `rgb8` whatever the encodings say; a
//!   grey image becomes grey RGB.
//! - Depth, compressed_depth_image_transport's `16UC1; compressedDepth png` (Humble): a
//!   12-byte configuration header (the compression format, an `i32`, and two `f32` depth
//!   quantisation parameters, native little-endian) before a 16-bit grey PNG of millimetres;
//!   `32FC1; compressedDepth png` holds inverse depth quantised as `q = a / d + b`, read back
//!   as `d = a / (q - b)`, 0 for none. (Layout from `compressed_depth_image_transport`'s
//!   `codec.cpp`, ros-perception/image_transport_plugins, humble.) RVL-compressed depth is
//!   refused by name.

use crate::store::keyframe_folder::decode_png_bytes;
use saner_shared::ros::sensor_msgs::{CompressedImage, Image};

/// The configuration header before a compressedDepth PNG.
const DEPTH_HEADER_BYTES: usize = 12;
/// A JPEG side no camera comes near (the D435i's largest frame is 1920 x 1080), as the PNG
/// reader's pixel limit.
const MAX_SIDE: usize = 8192;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Codec {
    Jpeg,
    Png,
}

fn signature(data: &[u8]) -> Option<Codec> {
    if data.starts_with(&[0xFF, 0xD8, 0xFF]) {
        Some(Codec::Jpeg)
    } else if data.starts_with(b"\x89PNG\r\n\x1a\n") {
        Some(Codec::Png)
    } else {
        None
    }
}

/// A compressed colour image as a raw `rgb8` image with the same header.
pub fn decode_color(message: &CompressedImage) -> Result<Image, String> {
    let format = message.format.to_ascii_lowercase();
    let named = if format.contains("jpeg") || format.contains("jpg") {
        Codec::Jpeg
    } else if format.contains("png") {
        Codec::Png
    } else {
        return Err(format!(
            "format {:?} is neither jpeg nor png, the codecs Saner reads",
            message.format
        ));
    };
    let found = signature(&message.data);
    if found != Some(named) {
        return Err(format!(
            "format {:?} names {named:?} but the data {}",
            message.format,
            match found {
                Some(other) => format!("is {other:?}"),
                None => "is neither JPEG nor PNG".to_owned(),
            }
        ));
    }
    let (width, height, rgb) = match named {
        Codec::Jpeg => decode_jpeg(&message.data)?,
        Codec::Png => decode_png_color(&message.data)?,
    };
    Ok(raw(message, width, height, "rgb8", 3, rgb))
}

fn raw(
    message: &CompressedImage,
    width: usize,
    height: usize,
    encoding: &str,
    bytes: usize,
    data: Vec<u8>,
) -> Image {
    Image {
        header: message.header.clone(),
        height: height as u32,
        width: width as u32,
        encoding: encoding.into(),
        is_bigendian: 0,
        step: (width * bytes) as u32,
        data,
    }
}

fn decode_jpeg(data: &[u8]) -> Result<(usize, usize, Vec<u8>), String> {
    use zune_jpeg::JpegDecoder;
    use zune_jpeg::zune_core::bytestream::ZCursor;
    use zune_jpeg::zune_core::colorspace::ColorSpace;
    use zune_jpeg::zune_core::options::DecoderOptions;
    let options = DecoderOptions::default()
        .jpeg_set_out_colorspace(ColorSpace::RGB)
        .set_max_width(MAX_SIDE)
        .set_max_height(MAX_SIDE);
    let mut decoder = JpegDecoder::new_with_options(ZCursor::new(data), options);
    decoder
        .decode_headers()
        .map_err(|e| format!("damaged JPEG image: {e:?}"))?;
    let info = decoder.info().ok_or("damaged JPEG image: no frame header")?;
    let (width, height) = (usize::from(info.width), usize::from(info.height));
    let pixels = decoder
        .decode()
        .map_err(|e| format!("damaged JPEG image: {e:?}"))?;
    if pixels.len() != width * height * 3 {
        return Err(format!(
            "the JPEG image decoded to {} bytes, not {width} x {height} RGB",
            pixels.len()
        ));
    }
    Ok((width, height, pixels))
}

fn decode_png_color(data: &[u8]) -> Result<(usize, usize, Vec<u8>), String> {
    use png::{BitDepth, ColorType};
    let png = decode_png_bytes(data)?;
    if png.depth != BitDepth::Eight {
        return Err(format!("a colour PNG must be 8-bit, not {:?}", png.depth));
    }
    // `decode_png_bytes` has refused a header claiming more pixels than any camera has.
    let n = png.width * png.height;
    let rgb: Vec<u8> = match png.color {
        ColorType::Rgb => png.bytes,
        ColorType::Rgba => png
            .bytes
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect(),
        ColorType::Grayscale => png.bytes.iter().flat_map(|&g| [g, g, g]).collect(),
        ColorType::GrayscaleAlpha => png
            .bytes
            .chunks_exact(2)
            .flat_map(|p| [p[0], p[0], p[0]])
            .collect(),
        other => return Err(format!("a {other:?} PNG is not a colour image Saner reads")),
    };
    if rgb.len() != n * 3 {
        return Err(format!(
            "the PNG image's {} samples do not fill {n} pixels",
            rgb.len()
        ));
    }
    Ok((png.width, png.height, rgb))
}

/// A compressedDepth image as a raw `16UC1` (millimetres) or `32FC1` (metres) image with the
/// same header.
pub fn decode_depth(message: &CompressedImage) -> Result<Image, String> {
    let (encoding, rest) = message
        .format
        .split_once(';')
        .map(|(e, r)| (e.trim(), r.trim()))
        .ok_or_else(|| {
            format!(
                "format {:?} is not image_transport's \"ENCODING; compressedDepth png\"",
                message.format
            )
        })?;
    let codec = rest
        .strip_prefix("compressedDepth")
        .map(str::trim)
        .ok_or_else(|| format!("format {:?} is not a compressedDepth image", message.format))?;
    match codec {
        // Before Humble the codec was not named; it was always PNG.
        "png" | "" => {}
        "rvl" => return Err("RVL-compressed depth is not supported; publish compressedDepth as png".into()),
        other => {
            return Err(format!(
                "compressedDepth codec {other:?} is not supported (png is)"
            ));
        }
    }
    let Some(png_data) = message.data.get(DEPTH_HEADER_BYTES..) else {
        return Err(format!(
            "{} bytes: shorter than the {DEPTH_HEADER_BYTES}-byte compressedDepth header",
            message.data.len()
        ));
    };
    let param = |at: usize| {
        f32::from_le_bytes([
            message.data[at],
            message.data[at + 1],
            message.data[at + 2],
            message.data[at + 3],
        ])
    };
    let (quant_a, quant_b) = (param(4), param(8));
    if signature(png_data) != Some(Codec::Png) {
        return Err("the compressedDepth data after its header is not a PNG image".into());
    }
    let png = decode_png_bytes(png_data)?;
    if (png.color, png.depth) != (png::ColorType::Grayscale, png::BitDepth::Sixteen) {
        return Err(format!(
            "a compressedDepth PNG must be 16-bit grey, not {:?} {:?}",
            png.color, png.depth
        ));
    }
    let n = png.width * png.height;
    if png.bytes.len() != n * 2 {
        return Err(format!(
            "the PNG image's {} bytes do not fill {n} 16-bit pixels",
            png.bytes.len()
        ));
    }
    // PNG's 16-bit samples are big-endian.
    let samples = png
        .bytes
        .chunks_exact(2)
        .map(|b| u16::from_be_bytes([b[0], b[1]]));
    match encoding {
        "16UC1" | "mono16" => {
            let data = samples.flat_map(u16::to_le_bytes).collect();
            Ok(raw(message, png.width, png.height, "16UC1", 2, data))
        }
        "32FC1" => {
            if !(quant_a.is_finite() && quant_b.is_finite()) || quant_a == 0.0 {
                return Err(format!(
                    "the inverse-depth parameters ({quant_a}, {quant_b}) cannot give depths"
                ));
            }
            let data = samples
                .map(|q| {
                    let d = if q == 0 {
                        0.0
                    } else {
                        quant_a / (f32::from(q) - quant_b)
                    };
                    // A quantised value at or below b is no depth the encoder could write.
                    if d.is_finite() && d > 0.0 { d } else { 0.0 }
                })
                .flat_map(f32::to_le_bytes)
                .collect();
            Ok(raw(message, png.width, png.height, "32FC1", 4, data))
        }
        other => Err(format!(
            "compressedDepth of {other:?} images is not supported (16UC1 and 32FC1 are)"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::keyframe_folder::encode_png;
    use saner_shared::ros::image::{depth_units, rgb_pixels};

    /// A 16 x 8 JPEG, left half red, right half blue, quality 0.95, made once by Chromium's
    /// encoder (a canvas filled with #ff0000 and #0000ff, `toDataURL('image/jpeg', 0.95)`,
    /// through playwright-core): an encoder independent of the decoder under test.
    const RED_BLUE_JPEG: &[u8] = include_bytes!("../../../tests/recording/red-blue.jpg");

    fn compressed(format: &str, data: Vec<u8>) -> CompressedImage {
        CompressedImage {
            format: format.into(),
            data,
            ..CompressedImage::default()
        }
    }

    #[test]
    fn jpeg_and_png_colour_images_decode_to_rgb8() {
        for format in ["jpeg", "rgb8; jpeg compressed bgr8"] {
            let image = decode_color(&compressed(format, RED_BLUE_JPEG.to_vec())).unwrap();
            assert_eq!(
                (image.width, image.height, image.encoding.as_str()),
                (16, 8, "rgb8")
            );
            let rgb = rgb_pixels(&image).unwrap();
            let at = |x: usize, y: usize| &rgb[(y * 16 + x) * 3..(y * 16 + x) * 3 + 3];
            let near = |p: &[u8], q: [u8; 3]| p.iter().zip(q).all(|(a, b)| a.abs_diff(b) < 24);
            assert!(near(at(2, 4), [255, 0, 0]), "{:?}", at(2, 4));
            assert!(near(at(13, 4), [0, 0, 255]), "{:?}", at(13, 4));
        }
        let pixels: Vec<u8> = (0..4 * 2 * 3).map(|v| v as u8 * 10).collect();
        let png = encode_png(4, 2, png::ColorType::Rgb, png::BitDepth::Eight, &pixels).unwrap();
        let image = decode_color(&compressed("png", png)).unwrap();
        assert_eq!(rgb_pixels(&image).unwrap(), pixels, "PNG is lossless");
        let grey = encode_png(2, 1, png::ColorType::Grayscale, png::BitDepth::Eight, &[7, 9]).unwrap();
        let image = decode_color(&compressed("mono8; png compressed mono8", grey)).unwrap();
        assert_eq!(rgb_pixels(&image).unwrap(), [7, 7, 7, 9, 9, 9]);
    }

    #[test]
    fn compressed_depth_decodes_to_millimetres_and_metres() {
        let mm: [u16; 4] = [0, 500, 1234, 6000];
        let be: Vec<u8> = mm.iter().flat_map(|v| v.to_be_bytes()).collect();
        let png = encode_png(2, 2, png::ColorType::Grayscale, png::BitDepth::Sixteen, &be).unwrap();
        let mut data = vec![0u8; DEPTH_HEADER_BYTES];
        data.extend_from_slice(&png);
        let image = decode_depth(&compressed("16UC1; compressedDepth png", data.clone())).unwrap();
        assert_eq!(
            (image.width, image.height, image.encoding.as_str()),
            (2, 2, "16UC1")
        );
        // Saner's units are 0.1 mm.
        assert_eq!(depth_units(&image).unwrap(), [0, 5000, 12340, 60000]);

        // Inverse depth: q = a / d + b, with a = 1000, b = 10: 2 m is 510, 1 m is 1010.
        let q: [u16; 3] = [0, 510, 1010];
        let be: Vec<u8> = q.iter().flat_map(|v| v.to_be_bytes()).collect();
        let png = encode_png(3, 1, png::ColorType::Grayscale, png::BitDepth::Sixteen, &be).unwrap();
        let mut data = Vec::new();
        data.extend_from_slice(&0i32.to_le_bytes());
        data.extend_from_slice(&1000f32.to_le_bytes());
        data.extend_from_slice(&10f32.to_le_bytes());
        data.extend_from_slice(&png);
        let image = decode_depth(&compressed("32FC1; compressedDepth png", data)).unwrap();
        assert_eq!(depth_units(&image).unwrap(), [0, 20000, 10000]);
    }

    #[test]
    fn bad_compressed_images_are_refused_saying_why() {
        let refused =
            |format: &str, data: &[u8]| decode_color(&compressed(format, data.to_vec())).unwrap_err();
        assert!(refused("tiff", RED_BLUE_JPEG).contains("neither jpeg nor png"));
        assert!(refused("png", RED_BLUE_JPEG).contains("is Jpeg"));
        assert!(refused("jpeg", b"not an image").contains("neither JPEG nor PNG"));
        let cut = &RED_BLUE_JPEG[..RED_BLUE_JPEG.len() / 2];
        assert!(
            refused("jpeg", cut).contains("damaged JPEG"),
            "{}",
            refused("jpeg", cut)
        );
        let depth = |format: &str, data: &[u8]| decode_depth(&compressed(format, data.to_vec())).unwrap_err();
        assert!(depth("16UC1", &[0; 20]).contains("compressedDepth png"));
        assert!(depth("16UC1; compressedDepth rvl", &[0; 20]).contains("RVL"));
        assert!(depth("16UC1; compressedDepth png", &[0; 5]).contains("shorter than"));
        assert!(depth("16UC1; compressedDepth png", &[0; 30]).contains("not a PNG"));
        let rgb = encode_png(1, 1, png::ColorType::Rgb, png::BitDepth::Eight, &[1, 2, 3]).unwrap();
        let mut data = vec![0u8; DEPTH_HEADER_BYTES];
        data.extend_from_slice(&rgb);
        assert!(depth("16UC1; compressedDepth png", &data).contains("16-bit grey"));
    }
}
