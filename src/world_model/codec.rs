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

/// Conv encoder: `d, 2d, 4d, 8d` channels for the depth `d` (Dreamer's
/// `cnn_depth`, 32 in the paper: 32-64-128-256), kernel 4, stride 2, ReLU;
/// 64x64x3 gives `8d x 2 x 2 = 32 d` features (1024 at the paper's depth).
#[derive(Debug)]
pub struct PixelEncoder {
    layers: Vec<(Tensor, Tensor)>,
}

/// The paper's (Dreamer's) convolution depth.
pub const PAPER_CNN_DEPTH: i64 = 32;

/// Width of the pixel encoder's output for the depth `d`: `8d` channels on a
/// 2x2 map.
pub fn pixel_embed(depth: i64) -> i64 {
    32 * depth
}

impl PixelEncoder {
    /// Builds the four conv layers of depth `depth` under `path` (`c0` .. `c3`).
    pub fn new(path: nn::Path, depth: i64) -> Self {
        let mut layers = Vec::new();
        let mut in_ch = 3;
        for (k, out_ch) in [depth, 2 * depth, 4 * depth, 8 * depth]
            .into_iter()
            .enumerate()
        {
            let p = &path / format!("c{k}");
            let init = conv_init(in_ch * 16);
            let w = p.var("weight", &[out_ch, in_ch, 4, 4], init);
            let b = p.var("bias", &[out_ch], init);
            layers.push((w, b));
            in_ch = out_ch;
        }
        Self { layers }
    }

    /// `[N, 3, 64, 64]` floats in `[-0.5, 0.5]` to `[N, 32 d]`.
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

/// Deconv decoder for the depth `d`: dense to `32 d`, then transposed convs
/// `4d` (k5), `2d` (k5), `d` (k6), 3 (k6), stride 2, ReLU between (at the
/// paper's d = 32: 1024, 128, 64, 32, 3); gives the mean of a 64x64x3
/// Normal with sigma `obs_std`.
#[derive(Debug)]
pub struct PixelDecoder {
    dense: nn::Linear,
    /// The first deconv acts on a 1x1 map, so it is a matrix product:
    /// weight `[32d, 4d, 5, 5]` as in `ConvTranspose2d`.
    first: (Tensor, Tensor),
    deconvs: Vec<(Tensor, Tensor, i64)>,
    depth: i64,
}

impl PixelDecoder {
    /// Builds the dense layer and four deconvs of depth `depth` under `path`.
    pub fn new(path: nn::Path, feature_size: i64, depth: i64) -> Self {
        let d = depth;
        let dense = linear(&path / "dense", feature_size, pixel_embed(d));
        let deconv = |k: usize, in_ch: i64, out_ch: i64, ks: i64| {
            let p = &path / format!("d{k}");
            let init = conv_init(out_ch * ks * ks);
            (
                p.var("weight", &[in_ch, out_ch, ks, ks], init),
                p.var("bias", &[out_ch], init),
            )
        };
        let first = deconv(0, pixel_embed(d), 4 * d, 5);
        let deconvs = [(4 * d, 2 * d, 5), (2 * d, d, 6), (d, 3, 6)]
            .into_iter()
            .enumerate()
            .map(|(k, (in_ch, out_ch, ks))| {
                let (w, b) = deconv(k + 1, in_ch, out_ch, ks);
                (w, b, ks)
            })
            .collect();
        Self {
            dense,
            first,
            deconvs,
            depth,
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
        let (embed, ch) = (pixel_embed(self.depth), 4 * self.depth);
        let mut x = channels_last(
            &(precision::matmul(&x, &w.view([embed, ch * 25])).view([n, ch, 5, 5])
                + b.view([1, ch, 1, 1]))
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

/// MLP decoder: features to the mean of the decoder's Normal over the state
/// vector: `symlog(x)` under the state vector's default, `reconstruction:
/// "symlog_mse"`, or the raw values under `"normal_log_lik"` (sigma
/// `obs_std`, 0.1 by default).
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
