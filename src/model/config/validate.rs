//! Consistency checks of a [`ModelConfig`]: channel chains, task counts, strides that the
//! necks can align, depth support.

use super::{ConfigError, ModelConfig, ModelType, ResNetConfig};

impl ModelConfig {
    /// Checks that the parts agree (channel chains, task counts, depth support).
    ///
    /// # Errors
    /// [`ConfigError::Inconsistent`] naming the first contradiction.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |m: String| Err(ConfigError::Inconsistent(m));
        self.img_backbone.validate("img_backbone")?;
        self.bev_backbone.validate("bev_backbone")?;
        let img_out: Vec<usize> = {
            let ch = self.img_backbone.stage_channels();
            self.img_backbone
                .out_indices
                .iter()
                .map(|&i| ch[i])
                .collect()
        };
        if img_out != self.img_neck.in_channels {
            return bad(format!(
                "img_neck.in_channels {:?} ≠ backbone outputs {img_out:?}",
                self.img_neck.in_channels
            ));
        }
        for (name, fpn) in [("img_neck", &self.img_neck), ("bev_neck", &self.bev_neck)] {
            let n = fpn.in_channels.len();
            if fpn.upsample_strides.len() != n || fpn.out_channels.len() != n {
                return bad(format!("{name}: per-level lists differ in length"));
            }
        }
        if self.img_neck.total_out() != self.height_net.in_channels {
            return bad("height_net.in_channels ≠ img_neck output".into());
        }
        match (self.model_type, &self.depth_bins, &self.fusion) {
            (ModelType::Bevheight, _, None) => {}
            (ModelType::Bevdepth, Some(d), None) if !d.spec().is_empty() => {}
            (ModelType::BevheightPlus, Some(d), Some(f)) if !d.spec().is_empty() => {
                if f.channels != self.lifted_channels() || f.heads == 0 || f.channels % f.heads != 0
                {
                    return bad(format!(
                        "fusion.channels {} must equal context + height bins {} and divide by fusion.heads",
                        f.channels,
                        self.lifted_channels()
                    ));
                }
            }
            (t, _, _) => {
                return bad(format!(
                    "model_type {t:?} needs: bevheight → no depth_bins use and no fusion; bevdepth → \
                     depth_bins (non-empty); bevheight_plus → depth_bins and fusion"
                ));
            }
        }
        if self.bev_backbone.in_channels != self.lifted_channels() {
            return bad(format!(
                "bev_backbone.in_channels {} ≠ lifted channels {} (context{})",
                self.bev_backbone.in_channels,
                self.lifted_channels(),
                if self.model_type == ModelType::BevheightPlus {
                    " + height bins"
                } else {
                    ""
                }
            ));
        }
        let mut bev_in = vec![self.lifted_channels()];
        let ch = self.bev_backbone.stage_channels();
        bev_in.extend(self.bev_backbone.out_indices.iter().map(|&i| ch[i]));
        if bev_in != self.bev_neck.in_channels {
            return bad(format!(
                "bev_neck.in_channels {:?} ≠ {bev_in:?}",
                self.bev_neck.in_channels
            ));
        }
        if self.bev_neck.total_out() != self.head.in_channels {
            return bad("head.in_channels ≠ bev_neck output".into());
        }
        if self.decode.min_radius.len() != self.head.tasks.len() {
            return bad("decode.min_radius length ≠ number of tasks".into());
        }
        let hn = &self.height_net;
        if !hn.mid_channels.is_multiple_of(hn.dcn_groups) {
            return bad("height_net.mid_channels not divisible by dcn_groups".into());
        }
        let (h, w, f) = (
            self.input.height,
            self.input.width,
            self.input.downsample_factor,
        );
        if !h.is_multiple_of(f) || !w.is_multiple_of(f) {
            return bad("input size not divisible by downsample_factor".into());
        }
        // The SECONDFPN levels only align when every stage divides the size exactly.
        let s = self.img_backbone.max_output_stride();
        if !h.is_multiple_of(s) || !w.is_multiple_of(s) {
            return bad(format!(
                "input {h}x{w} (input.height x input.width): both must be multiples of {s}, \
                 the image backbone's deepest output stride, so the img_neck levels align"
            ));
        }
        let s = self.bev_backbone.max_output_stride();
        let (ny, nx) = (self.grid.ny(), self.grid.nx());
        if !ny.is_multiple_of(s) || !nx.is_multiple_of(s) {
            return bad(format!(
                "BEV grid {ny}x{nx} (grid.y, grid.x): both must be multiples of {s}, the BEV \
                 trunk's deepest output stride, so the bev_neck levels align"
            ));
        }
        Ok(())
    }
}

impl ResNetConfig {
    /// Checks depth, stage count and per-stage lists; errors are prefixed with `name`.
    pub(super) fn validate(&self, name: &str) -> Result<(), ConfigError> {
        let bad = |m: String| Err(ConfigError::Inconsistent(format!("{name}: {m}")));
        if self.arch().is_none() {
            return bad(format!("unsupported ResNet depth {}", self.depth));
        }
        if !(1..=4).contains(&self.num_stages) {
            return bad(format!("num_stages {} not in 1..=4", self.num_stages));
        }
        if self.strides.len() < self.num_stages || self.dilations.len() < self.num_stages {
            return bad("strides/dilations shorter than num_stages".into());
        }
        if self.out_indices.iter().any(|&i| i >= self.num_stages) {
            return bad("out_index beyond num_stages".into());
        }
        Ok(())
    }
}
