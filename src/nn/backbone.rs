//! Backbones behind one description: a list of units (plain convolutions and inverted-residual
//! blocks) and the four units whose outputs are the stride 4, 8, 16 and 32 features the MOSTS head
//! consumes. Each supported network is a table that names its tensors; the forward pass is shared.
//!
//! * MobileNetV3-Large (the authors' `encode.mbnet_layer1..4`, d-li14 layout): stride-32 feature is
//!   the final 1x1 conv + BN + h-swish (960 channels).
//! * torchvision MobileNetV2 (`features.N`): the stride-32 feature is the final 1x1 conv + BN +
//!   ReLU6 (`features.18`, 1280 channels), the analogue of MobileNetV3's 960-channel conv; the
//!   stride 4/8/16 features end `features.3`, `.6`, `.13` (24, 32, 96 channels).
//! * EfficientNet-Lite0 (`_conv_stem`, `_blocks.N`, `_conv_head`; no SE, ReLU6, BN eps 1e-3, TF "SAME"
//!   padding as in the `efficientnet_pytorch` code its weights come from): features end
//!   `_blocks.2`, `.4`, `.10` and the head conv (24, 40, 112, 1280 channels).
//!
//! In a whole MOSTS model file the backbone tensors carry the prefix `encode.`; a backbone-only file
//! (`mosts.kind = backbone`) has none. Inputs and outputs are NHWC float32.

use super::layers::{Act, Conv2d, ConvSpec, Padding, SqueezeExcite};
use super::weights::{BackboneKind, WeightStore};

/// An inverted-residual (MBConv) block: [expand 1x1] -> depthwise -> [SE] -> project 1x1 [+ x].
#[derive(Debug, Clone)]
pub struct InvertedResidual {
    /// Optional 1x1 expansion with its activation.
    pub expand: Option<Conv2d>,
    /// Depthwise convolution (its fused activation runs before SE).
    pub dw: Conv2d,
    /// Optional squeeze-excite on the depthwise output.
    pub se: Option<SqueezeExcite>,
    /// Activation after SE (MobileNetV3 blocks with expansion put SE before the activation).
    pub post_se_act: Act,
    /// 1x1 linear projection.
    pub project: Conv2d,
    /// Identity shortcut (stride 1 and in == out).
    pub residual: bool,
}

/// One step of a backbone.
#[derive(Debug, Clone)]
pub enum Unit {
    /// A plain convolution (stem, final 1x1).
    Conv(Box<Conv2d>),
    /// An inverted-residual block.
    Block(Box<InvertedResidual>),
}

impl Unit {
    /// Output channels.
    pub fn cout(&self) -> usize {
        match self {
            Unit::Conv(c) => c.cout,
            Unit::Block(b) => b.project.cout,
        }
    }
}

/// A backbone: units, feature taps and their shapes for the planned input size.
#[derive(Debug, Clone)]
pub struct BackboneDesc {
    /// Which network.
    pub kind: BackboneKind,
    /// The units in order.
    pub units: Vec<Unit>,
    /// Indices of the units whose outputs are the stride 4, 8, 16, 32 features.
    pub taps: [usize; 4],
}

/// make_divisible of the MobileNet code: round to a multiple of `d`, never below 90% of `v`.
pub fn make_divisible(v: f64, d: usize) -> usize {
    let dd = d as f64;
    let mut n = (((v + dd / 2.0) / dd).floor() as usize * d).max(d);
    if (n as f64) < 0.9 * v {
        n += d;
    }
    n
}

struct BlockArgs<'a> {
    prefix: &'a str,
    /// Names of (expand conv, expand bn) when the block expands.
    expand: Option<(String, String)>,
    dw: (String, String),
    se: Option<String>,
    project: (String, String),
    cin: usize,
    hidden: usize,
    cout: usize,
    k: usize,
    stride: usize,
    act: Act,
    se_before_act: bool,
    padding: Padding,
}

fn load_block(ws: &mut WeightStore, a: BlockArgs<'_>) -> InvertedResidual {
    let p = a.prefix;
    let expand = a.expand.as_ref().map(|(w, bn)| {
        Conv2d::load(
            ws,
            ConvSpec {
                weight: &format!("{p}{w}"),
                bn: Some(&format!("{p}{bn}")),
                bias: None,
                cin: a.cin,
                cout: a.hidden,
                k: 1,
                stride: 1,
                depthwise: false,
                padding: a.padding,
                act: a.act,
            },
        )
    });
    let (dw_act, post_se_act) = if a.se.is_some() && a.se_before_act {
        (Act::Identity, a.act)
    } else {
        (a.act, Act::Identity)
    };
    let dw = Conv2d::load(
        ws,
        ConvSpec {
            weight: &format!("{p}{}", a.dw.0),
            bn: Some(&format!("{p}{}", a.dw.1)),
            bias: None,
            cin: a.hidden,
            cout: a.hidden,
            k: a.k,
            stride: a.stride,
            depthwise: true,
            padding: a.padding,
            act: dw_act,
        },
    );
    let se = a.se.as_ref().map(|name| {
        SqueezeExcite::load(
            ws,
            &format!("{p}{name}"),
            a.hidden,
            make_divisible(a.hidden as f64 / 4.0, 8),
        )
    });
    let project = Conv2d::load(
        ws,
        ConvSpec {
            weight: &format!("{p}{}", a.project.0),
            bn: Some(&format!("{p}{}", a.project.1)),
            bias: None,
            cin: a.hidden,
            cout: a.cout,
            k: 1,
            stride: 1,
            depthwise: false,
            padding: a.padding,
            act: Act::Identity,
        },
    );
    InvertedResidual {
        expand,
        dw,
        se,
        post_se_act,
        project,
        residual: a.stride == 1 && a.cin == a.cout,
    }
}

#[allow(clippy::too_many_arguments)]
fn plain_conv(
    ws: &mut WeightStore,
    weight: &str,
    bn: &str,
    cin: usize,
    cout: usize,
    k: usize,
    stride: usize,
    padding: Padding,
    act: Act,
) -> Unit {
    Unit::Conv(Box::new(Conv2d::load(
        ws,
        ConvSpec {
            weight,
            bn: Some(bn),
            bias: None,
            cin,
            cout,
            k,
            stride,
            depthwise: false,
            padding,
            act,
        },
    )))
}

/// MobileNetV3-Large: (kernel, hidden, out, SE, h-swish, stride) per block, grouped by the authors'
/// four stages.
type BlockRow = (usize, usize, usize, bool, bool, usize);
const MBV3_LARGE: [&[BlockRow]; 4] = [
    &[
        (3, 16, 16, false, false, 1),
        (3, 64, 24, false, false, 2),
        (3, 72, 24, false, false, 1),
    ],
    &[
        (5, 72, 40, true, false, 2),
        (5, 120, 40, true, false, 1),
        (5, 120, 40, true, false, 1),
    ],
    &[
        (3, 240, 80, false, true, 2),
        (3, 200, 80, false, true, 1),
        (3, 184, 80, false, true, 1),
        (3, 184, 80, false, true, 1),
        (3, 480, 112, true, true, 1),
        (3, 672, 112, true, true, 1),
    ],
    &[
        (5, 672, 160, true, true, 2),
        (5, 960, 160, true, true, 1),
        (5, 960, 160, true, true, 1),
    ],
];

fn mobilenet_v3_large(ws: &mut WeightStore, prefix: &str) -> BackboneDesc {
    let mut units = Vec::new();
    let mut taps = [0; 4];
    let mut cin = 16;
    let pad = Padding::Symmetric;
    for (s, blocks) in MBV3_LARGE.iter().enumerate() {
        let stage = format!("{prefix}mbnet_layer{}.", s + 1);
        let mut idx = 0;
        if s == 0 {
            let w = format!("{stage}0.0.weight");
            let bn = format!("{stage}0.1");
            units.push(plain_conv(ws, &w, &bn, 3, 16, 3, 2, pad, Act::HSwish));
            idx = 1;
        }
        for &(k, hidden, cout, se, hs, stride) in blocks.iter() {
            let block_prefix = format!("{stage}{idx}.conv.");
            let act = if hs { Act::HSwish } else { Act::Relu };
            let names = |i: usize| (format!("{i}.weight"), format!("{}", i + 1));
            let args = if hidden == cin {
                BlockArgs {
                    prefix: &block_prefix,
                    expand: None,
                    dw: names(0),
                    se: se.then(|| "3".to_string()),
                    project: names(4),
                    cin,
                    hidden,
                    cout,
                    k,
                    stride,
                    act,
                    se_before_act: false,
                    padding: pad,
                }
            } else {
                BlockArgs {
                    prefix: &block_prefix,
                    expand: Some(names(0)),
                    dw: names(3),
                    se: se.then(|| "5".to_string()),
                    project: names(7),
                    cin,
                    hidden,
                    cout,
                    k,
                    stride,
                    act,
                    se_before_act: true,
                    padding: pad,
                }
            };
            units.push(Unit::Block(Box::new(load_block(ws, args))));
            cin = cout;
            idx += 1;
        }
        if s == 3 {
            let w = format!("{stage}{idx}.weight");
            let bn = format!("{stage}{}", idx + 1);
            units.push(plain_conv(ws, &w, &bn, cin, 960, 1, 1, pad, Act::HSwish));
        }
        taps[s] = units.len() - 1;
    }
    BackboneDesc {
        kind: BackboneKind::MobileNetV3Large,
        units,
        taps,
    }
}

/// MobileNetV2 (torchvision): (expansion t, out c, repeats n, first stride s).
const MBV2: [(usize, usize, usize, usize); 7] = [
    (1, 16, 1, 1),
    (6, 24, 2, 2),
    (6, 32, 3, 2),
    (6, 64, 4, 2),
    (6, 96, 3, 1),
    (6, 160, 3, 2),
    (6, 320, 1, 1),
];

fn mobilenet_v2(ws: &mut WeightStore, prefix: &str) -> BackboneDesc {
    let pad = Padding::Symmetric;
    let mut units = vec![plain_conv(
        ws,
        &format!("{prefix}features.0.0.weight"),
        &format!("{prefix}features.0.1"),
        3,
        32,
        3,
        2,
        pad,
        Act::Relu6,
    )];
    let mut cin = 32;
    for &(t, c, n, s) in MBV2.iter() {
        for i in 0..n {
            let idx = units.len();
            let block_prefix = format!("{prefix}features.{idx}.conv.");
            let hidden = cin * t;
            let args = if t == 1 {
                BlockArgs {
                    prefix: &block_prefix,
                    expand: None,
                    dw: ("0.0.weight".into(), "0.1".into()),
                    se: None,
                    project: ("1.weight".into(), "2".into()),
                    cin,
                    hidden,
                    cout: c,
                    k: 3,
                    stride: if i == 0 { s } else { 1 },
                    act: Act::Relu6,
                    se_before_act: false,
                    padding: pad,
                }
            } else {
                BlockArgs {
                    prefix: &block_prefix,
                    expand: Some(("0.0.weight".into(), "0.1".into())),
                    dw: ("1.0.weight".into(), "1.1".into()),
                    se: None,
                    project: ("2.weight".into(), "3".into()),
                    cin,
                    hidden,
                    cout: c,
                    k: 3,
                    stride: if i == 0 { s } else { 1 },
                    act: Act::Relu6,
                    se_before_act: false,
                    padding: pad,
                }
            };
            units.push(Unit::Block(Box::new(load_block(ws, args))));
            cin = c;
        }
    }
    units.push(plain_conv(
        ws,
        &format!("{prefix}features.18.0.weight"),
        &format!("{prefix}features.18.1"),
        320,
        1280,
        1,
        1,
        pad,
        Act::Relu6,
    ));
    BackboneDesc {
        kind: BackboneKind::MobileNetV2,
        units,
        taps: [3, 6, 13, 18],
    }
}

/// EfficientNet-Lite0: (kernel, stride, expansion, out c, repeats).
const LITE0: [(usize, usize, usize, usize, usize); 7] = [
    (3, 1, 1, 16, 1),
    (3, 2, 6, 24, 2),
    (5, 2, 6, 40, 2),
    (3, 2, 6, 80, 3),
    (5, 1, 6, 112, 3),
    (5, 2, 6, 192, 4),
    (3, 1, 6, 320, 1),
];

fn efficientnet_lite0(ws: &mut WeightStore, prefix: &str) -> BackboneDesc {
    let pad = Padding::Same;
    let mut units = vec![plain_conv(
        ws,
        &format!("{prefix}_conv_stem.weight"),
        &format!("{prefix}_bn0"),
        3,
        32,
        3,
        2,
        pad,
        Act::Relu6,
    )];
    let mut cin = 32;
    let mut b = 0;
    for &(k, s, t, c, n) in LITE0.iter() {
        for i in 0..n {
            let block_prefix = format!("{prefix}_blocks.{b}.");
            let args = BlockArgs {
                prefix: &block_prefix,
                expand: (t != 1).then(|| ("_expand_conv.weight".into(), "_bn0".into())),
                dw: ("_depthwise_conv.weight".into(), "_bn1".into()),
                se: None,
                project: ("_project_conv.weight".into(), "_bn2".into()),
                cin,
                hidden: cin * t,
                cout: c,
                k,
                stride: if i == 0 { s } else { 1 },
                act: Act::Relu6,
                se_before_act: false,
                padding: pad,
            };
            units.push(Unit::Block(Box::new(load_block(ws, args))));
            cin = c;
            b += 1;
        }
    }
    units.push(plain_conv(
        ws,
        &format!("{prefix}_conv_head.weight"),
        &format!("{prefix}_bn1"),
        320,
        1280,
        1,
        1,
        pad,
        Act::Relu6,
    ));
    BackboneDesc {
        kind: BackboneKind::EfficientNetLite0,
        units,
        // Unit 0 is the stem: block b is unit b + 1.
        taps: [3, 5, 11, 17],
    }
}

impl BackboneDesc {
    /// Every convolution, in order (for quantising them at load).
    pub fn convs_mut(&mut self) -> Vec<&mut Conv2d> {
        let mut v = Vec::new();
        for u in &mut self.units {
            match u {
                Unit::Conv(c) => v.push(&mut **c),
                Unit::Block(b) => {
                    let b = &mut **b;
                    if let Some(e) = &mut b.expand {
                        v.push(e);
                    }
                    v.push(&mut b.dw);
                    v.push(&mut b.project);
                }
            }
        }
        v
    }

    /// Read a backbone's tensors (names under `prefix`, e.g. `encode.` in a MOSTS model file).
    pub fn load(ws: &mut WeightStore, kind: BackboneKind, prefix: &str) -> Self {
        let saved_eps = ws.bn_eps;
        ws.bn_eps = match kind {
            BackboneKind::EfficientNetLite0 => 1e-3,
            _ => 1e-5,
        };
        let desc = match kind {
            BackboneKind::MobileNetV3Large => mobilenet_v3_large(ws, prefix),
            BackboneKind::MobileNetV2 => mobilenet_v2(ws, prefix),
            BackboneKind::EfficientNetLite0 => efficientnet_lite0(ws, prefix),
        };
        ws.bn_eps = saved_eps;
        desc
    }

    /// Channel widths of the four features (stride 4, 8, 16, 32).
    pub fn feature_channels(&self) -> [usize; 4] {
        self.taps.map(|t| self.units[t].cout())
    }
}

/// The (name, PyTorch shape) list of every tensor backbone `kind` reads under `prefix`, in load
/// order (e.g. to check a converted ImageNet checkpoint before training).
pub fn expected_backbone_tensors(kind: BackboneKind, prefix: &str) -> Vec<(String, Vec<usize>)> {
    let mut ws = WeightStore::from_tensors(
        Default::default(),
        Default::default(),
        std::path::Path::new("<expected>"),
    );
    BackboneDesc::load(&mut ws, kind, prefix);
    ws.requested().to_vec()
}
