//! The 3-layer convolutional tower every network of the paper uses (8×8/4, 4×4/2, 3×3/1, as in
//! the A3C/DQN family), a fully connected projection to the feature width, and the mirrored
//! transposed-convolution decoder of the autoencoder and forward-dynamics heads.

use tch::nn::{self, Module};
use tch::Tensor;

use crate::domain::NetConfig;
use crate::domain::ENCODER_FEATURES;

const KERNELS: [i64; 3] = [8, 4, 3];
const STRIDES: [i64; 3] = [4, 2, 1];

/// Spatial side after each convolution for an input of side `resolution`.
pub fn conv_sides(resolution: i64) -> [i64; 3] {
    let mut side = resolution;
    let mut sides = [0; 3];
    for i in 0..3 {
        side = (side - KERNELS[i]) / STRIDES[i] + 1;
        sides[i] = side;
    }
    sides
}

/// conv ×3 → flatten → linear to `feature_dim`.
#[derive(Debug)]
pub struct ConvTower {
    convs: Vec<nn::Conv2D>,
    projection: nn::Linear,
}

impl ConvTower {
    /// The tower of `config.encoder`: the paper's convolutions over `[B, C, R, R]` frames, or,
    /// with a pretrained encoder, no convolutions and the projection over the frames' encoder
    /// features `[B, C, 1280]` (flattened), with the same names for the projection.
    pub fn new(path: nn::Path, in_channels: i64, resolution: i64, config: &NetConfig) -> ConvTower {
        if config.encoder.is_pretrained() {
            let projection = nn::linear(
                &path / "fc",
                in_channels * ENCODER_FEATURES,
                config.feature_dim,
                Default::default(),
            );
            return ConvTower {
                convs: Vec::new(),
                projection,
            };
        }
        let mut convs = Vec::with_capacity(3);
        let mut channels = in_channels;
        for i in 0..3 {
            let conv_config = nn::ConvConfig {
                stride: STRIDES[i],
                ..Default::default()
            };
            convs.push(nn::conv2d(
                &path / format!("conv{}", i + 1),
                channels,
                config.channels[i],
                KERNELS[i],
                conv_config,
            ));
            channels = config.channels[i];
        }
        let side = conv_sides(resolution)[2];
        assert!(
            side >= 1,
            "resolution {resolution} is too small for the convolutions"
        );
        let projection = nn::linear(
            &path / "fc",
            channels * side * side,
            config.feature_dim,
            Default::default(),
        );
        ConvTower { convs, projection }
    }

    /// `[B, C, R, R]` floats → `[B, feature_dim]` (linear, no activation: callers choose).
    pub fn forward(&self, input: &Tensor) -> Tensor {
        let mut x = input.shallow_clone();
        for conv in &self.convs {
            x = conv.forward(&x).relu();
        }
        self.projection.forward(&x.flatten(1, -1))
    }
}

/// linear → reshape → transposed conv ×3 → bilinear resize to exactly `R × R` → sigmoid; with
/// a pretrained encoder, linear → `[B, C, 1280]` features (the autoencoder and the forward
/// model then predict the encoder's features of the frames).
#[derive(Debug)]
pub struct Decoder {
    /// Predicts encoder features `[B, C, 1280]` instead of frames.
    features: Option<i64>,
    expand: nn::Linear,
    deconvs: Vec<nn::ConvTranspose2D>,
    channels: i64,
    side: i64,
    resolution: i64,
}

impl Decoder {
    pub fn new(
        path: nn::Path,
        in_features: i64,
        out_channels: i64,
        resolution: i64,
        config: &NetConfig,
    ) -> Decoder {
        if config.encoder.is_pretrained() {
            return Decoder {
                features: Some(out_channels),
                expand: nn::linear(
                    &path / "fc",
                    in_features,
                    out_channels * ENCODER_FEATURES,
                    Default::default(),
                ),
                deconvs: Vec::new(),
                channels: 0,
                side: 0,
                resolution,
            };
        }
        let side = conv_sides(resolution)[2];
        let channels = config.channels[2];
        let expand = nn::linear(
            &path / "fc",
            in_features,
            channels * side * side,
            Default::default(),
        );
        let plan = [
            (
                config.channels[2],
                config.channels[1],
                KERNELS[2],
                STRIDES[2],
            ),
            (
                config.channels[1],
                config.channels[0],
                KERNELS[1],
                STRIDES[1],
            ),
            (config.channels[0], out_channels, KERNELS[0], STRIDES[0]),
        ];
        let deconvs = plan
            .iter()
            .enumerate()
            .map(|(i, &(from, to, kernel, stride))| {
                let deconv_config = nn::ConvTransposeConfig {
                    stride,
                    ..Default::default()
                };
                nn::conv_transpose2d(
                    &path / format!("deconv{}", i + 1),
                    from,
                    to,
                    kernel,
                    deconv_config,
                )
            })
            .collect();
        Decoder {
            features: None,
            expand,
            deconvs,
            channels,
            side,
            resolution,
        }
    }

    /// `[B, in_features]` → `[B, out_channels, R, R]` in [0, 1].
    pub fn forward(&self, features: &Tensor) -> Tensor {
        let batch = features.size()[0];
        if let Some(channels) = self.features {
            return self
                .expand
                .forward(features)
                .reshape([batch, channels, ENCODER_FEATURES]);
        }
        let mut x = self.expand.forward(features).relu().reshape([
            batch,
            self.channels,
            self.side,
            self.side,
        ]);
        let last = self.deconvs.len() - 1;
        for (i, deconv) in self.deconvs.iter().enumerate() {
            x = deconv.forward(&x);
            if i != last {
                x = x.relu();
            }
        }
        if x.size()[2] != self.resolution {
            x = x.upsample_bilinear2d([self.resolution, self.resolution], false, None, None);
        }
        x.sigmoid()
    }
}
