//! Image to network input, and the prediction back to the image's size.
//!
//! The default reproduces transformers' `DPTImageProcessor` as the `*-hf`
//! checkpoints configure it: keep the aspect ratio, scale as little as
//! possible to 518 on one side, round both sides to multiples of 14, PIL
//! bicubic on the 8-bit image (Pillow's fixed-point resampler, ported
//! exactly: its antialiasing filter and 8-bit intermediate rows matter), then
//! ImageNet mean/std. The original repositories' rule is an option.

use image::RgbImage;

/// ImageNet channel means.
pub const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet channel standard deviations.
pub const STD: [f32; 3] = [0.229, 0.224, 0.225];

/// How the network input size is chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SizeRule {
    /// transformers: the side whose scale is closer to 1 reaches `target`,
    /// both sides rounded to multiples of 14.
    #[value(name = "hf")]
    HuggingFace,
    /// The original code's `lower_bound`: both sides at least `target`
    /// (the larger scale), rounded to multiples of 14, rounded up if below.
    LowerBound,
}

/// Preprocessing options.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Preprocess {
    /// Size rule.
    pub rule: SizeRule,
    /// Target side (518 for every published model).
    pub target: usize,
}

impl Default for Preprocess {
    fn default() -> Self {
        Self {
            rule: SizeRule::HuggingFace,
            target: 518,
        }
    }
}

fn constrain_to_multiple(x: f64, multiple: usize, min_val: usize) -> usize {
    let m = multiple as f64;
    // Python's round() rounds half to even.
    let r = x / m;
    let rounded = if (r - r.trunc()).abs() == 0.5 {
        2.0 * (r / 2.0).round()
    } else {
        r.round()
    };
    let y = (rounded * m) as usize;
    if y < min_val {
        ((x / m).ceil() * m) as usize
    } else {
        y
    }
}

impl Preprocess {
    /// Network input `(height, width)` for an image of `(height, width)`.
    pub fn input_size(&self, (h, w): (usize, usize)) -> (usize, usize) {
        let t = self.target as f64;
        let (sh, sw) = (t / h as f64, t / w as f64);
        let (sh, sw, min_val) = match self.rule {
            SizeRule::HuggingFace => {
                let s = if (1.0 - sw).abs() < (1.0 - sh).abs() {
                    sw
                } else {
                    sh
                };
                (s, s, 0)
            }
            SizeRule::LowerBound => {
                let s = sh.max(sw);
                (s, s, self.target)
            }
        };
        let oh = constrain_to_multiple(sh * h as f64, 14, min_val).max(14);
        let ow = constrain_to_multiple(sw * w as f64, 14, min_val).max(14);
        (oh, ow)
    }

    /// Resized, rescaled and normalised planar pixels `[3, H, W]` and `(H, W)`.
    pub fn pixels(&self, image: &RgbImage) -> (Vec<f32>, (usize, usize)) {
        let (w, h) = (image.width() as usize, image.height() as usize);
        let (oh, ow) = self.input_size((h, w));
        let resized = resize_bicubic_pil(image, ow as u32, oh as u32);
        (normalise(&resized), (oh, ow))
    }

    /// [`Preprocess::pixels`] plus the frame's size: the CPU half of a
    /// prediction, independent of the GPU so it can run on another thread.
    pub fn prepare(&self, image: &RgbImage) -> Prepared {
        let (pixels, input_size) = self.pixels(image);
        Prepared {
            pixels,
            input_size,
            frame_size: (image.height() as usize, image.width() as usize),
        }
    }
}

/// A frame ready for the network.
#[derive(Clone, Debug, PartialEq)]
pub struct Prepared {
    /// Normalised planar pixels `[3, H, W]`.
    pub pixels: Vec<f32>,
    /// Network input `(H, W)`.
    pub input_size: (usize, usize),
    /// The frame's `(height, width)`, the size of the returned depth.
    pub frame_size: (usize, usize),
}

/// `(x / 255 - mean) / std`, planar `[3, H, W]`.
pub fn normalise(image: &RgbImage) -> Vec<f32> {
    let n = (image.width() * image.height()) as usize;
    let mut out = vec![0f32; 3 * n];
    for (i, p) in image.pixels().enumerate() {
        for c in 0..3 {
            out[c * n + i] = (p[c] as f32 * (1.0 / 255.0) - MEAN[c]) / STD[c];
        }
    }
    out
}

const PRECISION_BITS: u32 = 32 - 8 - 2;

/// Pillow's bicubic filter (a = -0.5, unlike PyTorch's -0.75).
fn bicubic(x: f64) -> f64 {
    let a = -0.5;
    let x = x.abs();
    if x < 1.0 {
        ((a + 2.0) * x - (a + 3.0)) * x * x + 1.0
    } else if x < 2.0 {
        (((x - 5.0) * x + 8.0) * x - 4.0) * a
    } else {
        0.0
    }
}

/// Pillow's `precompute_coeffs` + `normalize_coeffs_8bpc`: per output pixel
/// the first input index and fixed-point weights.
fn coefficients(in_size: usize, out_size: usize) -> Vec<(usize, Vec<i32>)> {
    let scale = in_size as f64 / out_size as f64;
    let filterscale = scale.max(1.0);
    let support = 2.0 * filterscale;
    (0..out_size)
        .map(|xx| {
            let center = (xx as f64 + 0.5) * scale;
            let ss = 1.0 / filterscale;
            let xmin = ((center - support + 0.5) as i64).max(0) as usize;
            let xmax = ((center + support + 0.5) as i64).min(in_size as i64) as usize;
            let w: Vec<f64> = (xmin..xmax)
                .map(|x| bicubic((x as f64 - center + 0.5) * ss))
                .collect();
            let total: f64 = w.iter().sum();
            let k = w
                .iter()
                .map(|&v| {
                    let v = if total != 0.0 { v / total } else { v };
                    let f = v * (1u64 << PRECISION_BITS) as f64;
                    if f < 0.0 {
                        (f - 0.5) as i32
                    } else {
                        (f + 0.5) as i32
                    }
                })
                .collect();
            (xmin, k)
        })
        .collect()
}

fn clip8(acc: i64) -> u8 {
    (acc >> PRECISION_BITS).clamp(0, 255) as u8
}

/// `PIL.Image.resize(size, Image.BICUBIC)` on an RGB image, bit for bit:
/// horizontal pass first into 8-bit rows, then vertical.
pub fn resize_bicubic_pil(image: &RgbImage, width: u32, height: u32) -> RgbImage {
    let (iw, ih) = (image.width() as usize, image.height() as usize);
    let (ow, oh) = (width as usize, height as usize);
    let src = image.as_raw();
    let half = 1i64 << (PRECISION_BITS - 1);
    let horizontal = if ow != iw {
        let kx = coefficients(iw, ow);
        let mut tmp = vec![0u8; ih * ow * 3];
        for y in 0..ih {
            for (x, (x0, k)) in kx.iter().enumerate() {
                for c in 0..3 {
                    let acc = k.iter().enumerate().fold(half, |acc, (i, &kv)| {
                        acc + src[(y * iw + x0 + i) * 3 + c] as i64 * kv as i64
                    });
                    tmp[(y * ow + x) * 3 + c] = clip8(acc);
                }
            }
        }
        tmp
    } else {
        src.clone()
    };
    let out = if oh != ih {
        let ky = coefficients(ih, oh);
        let mut out = vec![0u8; oh * ow * 3];
        for (y, (y0, k)) in ky.iter().enumerate() {
            for x in 0..ow {
                for c in 0..3 {
                    let acc = k.iter().enumerate().fold(half, |acc, (i, &kv)| {
                        acc + horizontal[((y0 + i) * ow + x) * 3 + c] as i64 * kv as i64
                    });
                    out[(y * ow + x) * 3 + c] = clip8(acc);
                }
            }
        }
        out
    } else {
        horizontal
    };
    RgbImage::from_raw(width, height, out).expect("buffer of the right size")
}
