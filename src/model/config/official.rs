//! The official BEVHeight config dict (`backbone_conf`, `head_conf`, `ida_aug_conf`,
//! `img_conf`, as the golden's `bevheight_meta.json` → `config` holds it) → [`ModelConfig`].

use serde_json::Value;

use super::*;

impl ModelConfig {
    /// Builds the configuration from the official BEVHeight config dict (the
    /// `bevheight_meta.json` → `config` object, or the exp file's dicts dumped to JSON):
    /// keys `backbone_conf`, `head_conf`, `ida_aug_conf`, `img_conf`.
    ///
    /// The official code fixes what the dict does not carry: α = 1.5 bins, no maxpool in the BEV
    /// trunk, ASPP dilations 1/6/12/18, DCN groups 4, heatmap 2 convs, final kernel 3.
    ///
    /// # Errors
    /// [`ConfigError::Official`] when a needed key is missing or mistyped, then any
    /// [`validate`](Self::validate) error.
    pub fn from_official(config: &serde_json::Value) -> Result<Self, ConfigError> {
        parse(config)
    }
}

fn get<'a>(v: &'a Value, path: &str) -> Result<&'a Value, ConfigError> {
    path.split('.').try_fold(v, |v, k| {
        v.get(k)
            .ok_or_else(|| ConfigError::Official(format!("missing key `{path}`")))
    })
}
fn f64_at(v: &Value, path: &str) -> Result<f64, ConfigError> {
    get(v, path)?
        .as_f64()
        .ok_or_else(|| ConfigError::Official(format!("`{path}` is not a number")))
}
fn usize_at(v: &Value, path: &str) -> Result<usize, ConfigError> {
    let x = f64_at(v, path)?;
    Ok(x as usize)
}
fn f64s(v: &Value, path: &str) -> Result<Vec<f64>, ConfigError> {
    get(v, path)?
        .as_array()
        .ok_or_else(|| ConfigError::Official(format!("`{path}` is not a list")))?
        .iter()
        .map(|x| {
            x.as_f64()
                .ok_or_else(|| ConfigError::Official(format!("`{path}` has a non-number")))
        })
        .collect()
}
fn usizes(v: &Value, path: &str) -> Result<Vec<usize>, ConfigError> {
    Ok(f64s(v, path)?.into_iter().map(|x| x as usize).collect())
}
fn arr3(v: &Value, path: &str) -> Result<[f64; 3], ConfigError> {
    let x = f64s(v, path)?;
    x.try_into()
        .map_err(|_| ConfigError::Official(format!("`{path}` must have 3 entries")))
}
fn opt<T>(r: Result<T, ConfigError>, default: T) -> T {
    r.unwrap_or(default)
}

fn resnet(v: &Value, path: &str, maxpool: bool) -> Result<ResNetConfig, ConfigError> {
    let p = |k: &str| format!("{path}.{k}");
    let depth = usize_at(v, &p("depth"))?;
    let mut r = ResNetConfig::mmdet(depth);
    r.in_channels = opt(usize_at(v, &p("in_channels")), 3);
    r.base_channels = opt(usize_at(v, &p("base_channels")), 64);
    r.stem_channels = usize_at(v, &p("stem_channels")).ok();
    r.num_stages = opt(usize_at(v, &p("num_stages")), 4);
    r.strides = opt(usizes(v, &p("strides")), vec![1, 2, 2, 2]);
    r.dilations = opt(usizes(v, &p("dilations")), vec![1, 1, 1, 1]);
    r.out_indices = opt(usizes(v, &p("out_indices")), vec![0, 1, 2, 3]);
    r.maxpool = maxpool;
    Ok(r)
}

fn fpn(v: &Value, path: &str) -> Result<SecondFpnConfig, ConfigError> {
    let p = |k: &str| format!("{path}.{k}");
    Ok(SecondFpnConfig {
        in_channels: usizes(v, &p("in_channels"))?,
        upsample_strides: f64s(v, &p("upsample_strides"))?,
        out_channels: usizes(v, &p("out_channels"))?,
        bn_eps: 1e-3,
    })
}

fn head_spec(v: &Value, name: &str) -> Result<HeadSpec, ConfigError> {
    let x = usizes(v, &format!("head_conf.common_heads.{name}"))?;
    match x.as_slice() {
        [channels, num_conv] => Ok(HeadSpec {
            channels: *channels,
            num_conv: *num_conv,
        }),
        _ => Err(ConfigError::Official(format!(
            "common_heads.{name} must be [ch, n]"
        ))),
    }
}

fn parse(v: &Value) -> Result<ModelConfig, ConfigError> {
    let final_dim = usizes(v, "ida_aug_conf.final_dim")?;
    let [height, width] = final_dim[..] else {
        return Err(ConfigError::Official("final_dim must be [H, W]".into()));
    };
    let mean = f64s(v, "img_conf.img_mean")?;
    let std = f64s(v, "img_conf.img_std")?;
    let to3 = |x: Vec<f64>, n: &str| -> Result<[f32; 3], ConfigError> {
        let x: Vec<f32> = x.into_iter().map(|x| x as f32).collect();
        x.try_into()
            .map_err(|_| ConfigError::Official(format!("{n} must have 3 entries")))
    };
    let to_rgb = get(v, "img_conf.to_rgb")
        .ok()
        .and_then(Value::as_bool)
        .unwrap_or(true);
    let d_bound = arr3(v, "backbone_conf.d_bound")?;
    let ctx = usize_at(v, "backbone_conf.output_channels")?;
    let tasks: Vec<TaskConfig> = get(v, "head_conf.tasks")?
        .as_array()
        .ok_or_else(|| ConfigError::Official("head_conf.tasks is not a list".into()))?
        .iter()
        .map(|t| {
            let names = t
                .get("class_names")
                .and_then(Value::as_array)
                .ok_or_else(|| ConfigError::Official("task without class_names".into()))?;
            Ok(TaskConfig {
                class_names: names
                    .iter()
                    .map(|n| n.as_str().unwrap_or_default().to_string())
                    .collect(),
            })
        })
        .collect::<Result<_, ConfigError>>()?;
    let pcr = f64s(v, "head_conf.bbox_coder.post_center_range")?;
    let post_center_range: [f32; 6] = pcr
        .iter()
        .map(|&x| x as f32)
        .collect::<Vec<_>>()
        .try_into()
        .map_err(|_| ConfigError::Official("post_center_range must have 6 entries".into()))?;
    let vs = f64s(v, "head_conf.bbox_coder.voxel_size")?;
    let pc = f64s(v, "head_conf.bbox_coder.pc_range")?;
    if vs.len() < 2 || pc.len() < 2 {
        return Err(ConfigError::Official(
            "bbox_coder voxel_size/pc_range too short".into(),
        ));
    }
    let head_in = usize_at(v, "head_conf.in_channels")?;
    let mut cfg = ModelConfig {
        model_type: ModelType::Bevheight,
        depth_bins: None,
        fusion: None,
        input: InputConfig {
            height,
            width,
            source_height: usize_at(v, "ida_aug_conf.H")?,
            source_width: usize_at(v, "ida_aug_conf.W")?,
            mean: to3(mean, "img_mean")?,
            std: to3(std, "img_std")?,
            bgr: to_rgb,
            downsample_factor: usize_at(v, "backbone_conf.downsample_factor")?,
        },
        img_backbone: resnet(v, "backbone_conf.img_backbone_conf", true)?,
        img_neck: fpn(v, "backbone_conf.img_neck_conf")?,
        height_net: HeightNetConfig {
            in_channels: usize_at(v, "backbone_conf.height_net_conf.in_channels")?,
            mid_channels: usize_at(v, "backbone_conf.height_net_conf.mid_channels")?,
            context_channels: ctx,
            mlp_input_dim: default_mlp_input(),
            num_blocks: default_num_blocks(),
            aspp_dilations: default_aspp(),
            dcn_groups: default_dcn_groups(),
            dcn_offset_groups: 1,
        },
        bins: HeightBinsConfig {
            min_m: d_bound[0],
            max_m: d_bound[1],
            count: d_bound[2] as usize,
            alpha: 1.5,
        },
        grid: BevGridConfig {
            x: arr3(v, "backbone_conf.x_bound")?,
            y: arr3(v, "backbone_conf.y_bound")?,
            z: arr3(v, "backbone_conf.z_bound")?,
        },
        bev_backbone: resnet(v, "head_conf.bev_backbone_conf", false)?,
        bev_neck: fpn(v, "head_conf.bev_neck_conf")?,
        head: CenterHeadConfig {
            in_channels: head_in,
            share_conv_channels: opt(usize_at(v, "head_conf.share_conv_channel"), 64),
            head_conv: opt(usize_at(v, "head_conf.separate_head.head_conv"), 64),
            final_kernel: opt(usize_at(v, "head_conf.separate_head.final_kernel"), 3),
            heatmap_num_conv: opt(usize_at(v, "head_conf.num_heatmap_convs"), 2),
            common_heads: CommonHeads {
                reg: head_spec(v, "reg")?,
                height: head_spec(v, "height")?,
                dim: head_spec(v, "dim")?,
                rot: head_spec(v, "rot")?,
                vel: head_spec(v, "vel")?,
            },
            tasks,
        },
        decode: DecodeConfig {
            max_num: usize_at(v, "head_conf.bbox_coder.max_num")?,
            score_threshold: f64_at(v, "head_conf.bbox_coder.score_threshold")? as f32,
            post_center_range,
            out_size_factor: usize_at(v, "head_conf.bbox_coder.out_size_factor")?,
            voxel_size: [vs[0] as f32, vs[1] as f32],
            pc_range: [pc[0] as f32, pc[1] as f32],
            min_radius: f64s(v, "head_conf.test_cfg.min_radius")?
                .into_iter()
                .map(|x| x as f32)
                .collect(),
            post_max_size: usize_at(v, "head_conf.test_cfg.post_max_size")?,
        },
    };
    // [BHP] configs carry `model_type` (0 BEVDepth, 1 BEVHeight, 2 BEVHeight++), and then
    // `d_bound` is the depth range and `h_bound` the (uniform) height bins.
    let model_type = get(v, "backbone_conf.model_type")
        .or_else(|_| get(v, "model_type"))
        .ok()
        .and_then(Value::as_u64);
    if let Some(t) = model_type {
        cfg.model_type = match t {
            0 => ModelType::Bevdepth,
            1 => ModelType::Bevheight,
            2 => ModelType::BevheightPlus,
            other => {
                return Err(ConfigError::Official(format!(
                    "model_type {other}: expected 0 (BEVDepth), 1 (BEVHeight) or 2 (BEVHeight++)"
                )));
            }
        };
        if t != 1 {
            cfg.depth_bins = Some(DepthBinsConfig {
                min_m: d_bound[0],
                max_m: d_bound[1],
                step_m: d_bound[2],
            });
            if let Ok(h) = arr3(v, "backbone_conf.h_bound") {
                cfg.bins = HeightBinsConfig {
                    min_m: h[0],
                    max_m: h[1],
                    count: h[2] as usize,
                    alpha: 1.0,
                };
            }
        } else if let Ok(h) = arr3(v, "backbone_conf.h_bound") {
            cfg.bins = HeightBinsConfig {
                min_m: h[0],
                max_m: h[1],
                count: h[2] as usize,
                alpha: 1.0,
            };
        }
        if t == 2 {
            cfg.fusion = Some(crate::model::dh_fusion::DhFusionConfig {
                channels: cfg.lifted_channels(),
                heads: 8,
                points: 4,
                layers: 3,
                ffn_channels: 256,
                query: crate::model::dh_fusion::FusionQuery::Roadside,
            });
        }
    }
    cfg.validate()?;
    Ok(cfg)
}
