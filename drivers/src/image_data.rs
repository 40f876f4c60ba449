//! Camera images as recorded: raw `sensor_msgs/Image` or `CompressedImage` (JPEG, PNG),
//! decoded on demand so that unused colour frames cost nothing.

use crate::msg::{CompressedImage, Header, Image};
use crate::Error;

#[derive(Clone, Debug)]
pub enum ImageData {
    Raw(Image),
    Compressed(CompressedImage),
}

impl ImageData {
    pub fn header(&self) -> &Header {
        match self {
            ImageData::Raw(i) => &i.header,
            ImageData::Compressed(c) => &c.header,
        }
    }

    /// Decodes to a raw image: colour to `rgb8`, single-channel to `mono8` (16-bit PNG to `16UC1`).
    /// Raw images are returned as they are.
    pub fn decode(&self, source: &str) -> Result<Image, Error> {
        match self {
            ImageData::Raw(i) => Ok(i.clone()),
            ImageData::Compressed(c) => decode_compressed(c, source),
        }
    }
}

fn decode_compressed(c: &CompressedImage, source: &str) -> Result<Image, Error> {
    let img = image::load_from_memory(&c.data).map_err(|e| {
        Error::Other(format!(
            "{source}: cannot decode compressed image (format `{}`): {e}",
            c.format
        ))
    })?;
    Ok(from_dynamic(c.header.clone(), img))
}

/// Converts a decoded image to a ROS image, keeping one channel where the source has one.
pub fn from_dynamic(header: Header, img: image::DynamicImage) -> Image {
    use image::DynamicImage as D;
    let (width, height) = (img.width(), img.height());
    let (encoding, step, data) = match img {
        D::ImageLuma8(g) => ("mono8", width, g.into_raw()),
        D::ImageLuma16(g) => (
            "16UC1",
            width * 2,
            g.into_raw().iter().flat_map(|v| v.to_le_bytes()).collect(),
        ),
        other => ("rgb8", width * 3, other.to_rgb8().into_raw()),
    };
    Image {
        header,
        height,
        width,
        encoding: encoding.into(),
        is_bigendian: false,
        step,
        data,
    }
}

/// Reads a PNG or JPEG file into a ROS image.
pub fn read_image_file(path: &std::path::Path) -> Result<Image, Error> {
    let bytes = crate::read_file(path)?;
    let img = image::load_from_memory(&bytes)
        .map_err(|e| Error::file(path, format!("cannot decode image: {e}")))?;
    Ok(from_dynamic(Header::default(), img))
}

/// Encodes an `rgb8` or `mono8` image as JPEG (quality 0-100) or PNG.
pub fn encode(img: &Image, format: &str, quality: u8) -> Result<Vec<u8>, Error> {
    let color = match img.encoding.as_str() {
        "rgb8" => image::ExtendedColorType::Rgb8,
        "mono8" => image::ExtendedColorType::L8,
        e => return Err(Error::Other(format!("cannot encode a `{e}` image"))),
    };
    let mut out = Vec::new();
    let r = match format {
        "jpeg" => image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, quality)
            .encode(&img.data, img.width, img.height, color),
        "png" => {
            use image::ImageEncoder;
            image::codecs::png::PngEncoder::new(&mut out)
                .write_image(&img.data, img.width, img.height, color)
        }
        f => return Err(Error::Other(format!("unknown image format `{f}`"))),
    };
    r.map_err(|e| Error::Other(format!("cannot encode {format}: {e}")))?;
    Ok(out)
}

/// Writes an `rgb8` image as a PNG file, atomically.
pub fn write_png(path: &std::path::Path, img: &Image) -> Result<(), Error> {
    let bytes = encode(img, "png", 0)?;
    let tmp = path.with_extension("png.tmp");
    std::fs::write(&tmp, bytes).map_err(|e| Error::file(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::file(path, e))
}
