//! Observation encoders and decoders: Dreamer's conv stack for 64x64 pixels
//! and MLPs for proprioceptive state vectors.

use crate::nn::{linear, precision, Mlp, MlpConfig};
use tch::nn::{self, Module};
use tch::Tensor;

/// Uniform `±1/sqrt(fan_in)` with PyTorch's fan-in for a conv weight of
/// shape `[a, b, k, k]` (`b * k * k`; for transposed convs torch also uses
/// dimension 1), so initial weights match `nn.Conv2d`/`nn.ConvTranspose2d`.
fn conv_init(fan_in: i64) -> nn::Init {
    let bound = 1.0 / (fan_in as f64).sqrt();
    nn::Init::Uniform {
        lo: -bound,
        up: bound,
    }
}

/// The same `[N, C, H, W]` tensor stored channels-last (NHWC strides).
/// libtorch's oneDNN convolutions and transposed convolutions take their
/// faster NHWC path for such inputs and keep that layout in their outputs;
/// the values are those of the plain layout (measured here at the paper's
/// sizes: encoder forward+backward about 30% faster, decoder about 10%).
/// A tensor already stored so (the world model's preprocessing makes its
/// pixels channels-last) is returned as it is, without a copy.
pub fn channels_last(x: &Tensor) -> Tensor {
    x.permute([0, 2, 3, 1]).contiguous().permute([0, 3, 1, 2])
}

/// Conv encoder: 32-64-128-256 channels, kernel 4, stride 2, ReLU;
/// 64x64x3 gives 256x2x2 = 1024 features.
#[derive(Debug)]
pub struct PixelEncoder {
    layers: Vec<(Tensor, Tensor)>,
}

/// Width of the pixel encoder's output.
pub const PIXEL_EMBED: i64 = 1024;

impl PixelEncoder {
    /// Builds the four conv layers under `path` (`c0` .. `c3`).
    pub fn new(path: nn::Path) -> Self {
        let mut layers = Vec::new();
        let mut in_ch = 3;
        for (k, out_ch) in [32i64, 64, 128, 256].into_iter().enumerate() {
            let p = &path / format!("c{k}");
            let init = conv_init(in_ch * 16);
            let w = p.var("weight", &[out_ch, in_ch, 4, 4], init);
            let b = p.var("bias", &[out_ch], init);
            layers.push((w, b));
            in_ch = out_ch;
        }
        Self { layers }
    }

    /// `[N, 3, 64, 64]` floats in `[-0.5, 0.5]` to `[N, 1024]`.
    pub fn forward(&self, obs: &Tensor) -> Tensor {
        let mut x = channels_last(obs);
        for (w, b) in &self.layers {
            // In place: a convolution's backward reads its input, not its output.
            x = precision::conv2d_stride2(&x, w, b).relu_();
        }
        let x = precision::to_fp32(x);
        // Flattening in (C, H, W) order copies out of the channels-last layout.
        x.flatten(1, -1)
    }
}

/// Deconv decoder: dense to 1024, then transposed convs 128 (k5), 64 (k5),
/// 32 (k6), 3 (k6), stride 2, ReLU between; gives the mean of a 64x64x3
/// Normal with sigma 1.
#[derive(Debug)]
pub struct PixelDecoder {
    dense: nn::Linear,
    /// The first deconv acts on a 1x1 map, so it is a matrix product:
    /// weight `[1024, 128, 5, 5]` as in `ConvTranspose2d`.
    first: (Tensor, Tensor),
    deconvs: Vec<(Tensor, Tensor, i64)>,
}

impl PixelDecoder {
    /// Builds the dense layer and four deconvs under `path`.
    pub fn new(path: nn::Path, feature_size: i64) -> Self {
        let dense = linear(&path / "dense", feature_size, 1024);
        let deconv = |k: usize, in_ch: i64, out_ch: i64, ks: i64| {
            let p = &path / format!("d{k}");
            let init = conv_init(out_ch * ks * ks);
            (
                p.var("weight", &[in_ch, out_ch, ks, ks], init),
                p.var("bias", &[out_ch], init),
            )
        };
        let first = deconv(0, 1024, 128, 5);
        let deconvs = vec![
            {
                let (w, b) = deconv(1, 128, 64, 5);
                (w, b, 5)
            },
            {
                let (w, b) = deconv(2, 64, 32, 6);
                (w, b, 6)
            },
            {
                let (w, b) = deconv(3, 32, 3, 6);
                (w, b, 6)
            },
        ];
        Self {
            dense,
            first,
            deconvs,
        }
    }

    /// Features `[N, F]` to image means `[N, 3, 64, 64]`, in the plain layout.
    pub fn forward(&self, features: &Tensor) -> Tensor {
        self.forward_channels_last(features).contiguous()
    }

    /// [`PixelDecoder::forward`] as the transposed convolutions leave it,
    /// channels-last: the training loss compares it with channels-last
    /// targets, saving a copy of the batch's images.
    pub fn forward_channels_last(&self, features: &Tensor) -> Tensor {
        let n = features.size()[0];
        let x = precision::apply_linear(&self.dense, features);
        // A stride-2 transposed conv of a 1x1 input is x @ W: one GEMM instead of col2im.
        let (w, b) = &self.first;
        let mut x = channels_last(
            &(precision::matmul(&x, &w.view([1024, 128 * 25])).view([n, 128, 5, 5])
                + b.view([1, 128, 1, 1]))
            .relu(),
        );
        let last = self.deconvs.len() - 1;
        for (k, (w, b, _)) in self.deconvs.iter().enumerate() {
            x = precision::conv_transpose2d_stride2(&x, w, b);
            if k < last {
                x = x.relu_();
            }
        }
        precision::to_fp32(x)
    }
}

/// MLP encoder for state vectors.
#[derive(Debug)]
pub struct ProprioEncoder(Mlp);

impl ProprioEncoder {
    /// `dim` inputs to `embed` features through `mlp` hidden layers.
    pub fn new(path: nn::Path, dim: i64, embed: i64, mlp: &MlpConfig) -> Self {
        Self(Mlp::new(path, dim, embed, mlp))
    }

    /// `[N, dim]` to `[N, embed]` (ELU on the output, as a hidden layer).
    pub fn forward(&self, obs: &Tensor) -> Tensor {
        self.0.forward(obs).elu()
    }
}

/// MLP decoder: features to the mean of a sigma-1 Normal over the state vector.
#[derive(Debug)]
pub struct ProprioDecoder(Mlp);

impl ProprioDecoder {
    /// Features to `dim` means through `mlp` hidden layers.
    pub fn new(path: nn::Path, feature_size: i64, dim: i64, mlp: &MlpConfig) -> Self {
        Self(Mlp::new(path, feature_size, dim, mlp))
    }

    /// `[N, F]` to `[N, dim]`.
    pub fn forward(&self, features: &Tensor) -> Tensor {
        self.0.forward(features)
    }
}
