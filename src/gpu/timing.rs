//! Per-pass GPU times from timestamp queries (`--profile`, benchmarks).

use super::Context;
use crate::{Error, Result};
use ash::vk;

/// Timestamps written around the passes of one batch.
pub struct Timer {
    pool: vk::QueryPool,
    labels: Vec<String>,
    capacity: u32,
    period_ns: f64,
    device: ash::Device,
    enabled: bool,
}

impl Timer {
    /// A timer for up to `capacity − 1` passes. On a device without timestamp
    /// support it records nothing and reports no times.
    pub fn new(ctx: &Context, capacity: u32) -> Result<Timer> {
        let pool = if ctx.timestamps {
            unsafe {
                ctx.device.create_query_pool(
                    &vk::QueryPoolCreateInfo::default()
                        .query_type(vk::QueryType::TIMESTAMP)
                        .query_count(capacity),
                    None,
                )
            }
            .map_err(|e| Error::Gpu(format!("timestamp query pool: {e}")))?
        } else {
            vk::QueryPool::null()
        };
        Ok(Timer {
            pool,
            labels: Vec::new(),
            capacity,
            period_ns: ctx.properties.limits.timestamp_period as f64,
            device: ctx.device.clone(),
            enabled: ctx.timestamps,
        })
    }

    /// Resets the queries and writes the starting timestamp; call first in the command buffer.
    pub fn begin(&mut self, cb: vk::CommandBuffer) {
        self.labels.clear();
        if !self.enabled {
            return;
        }
        unsafe {
            self.device.cmd_reset_query_pool(cb, self.pool, 0, self.capacity);
            self.device
                .cmd_write_timestamp(cb, vk::PipelineStageFlags::BOTTOM_OF_PIPE, self.pool, 0);
        }
    }

    /// Marks the end of the pass called `label` (the time since the previous mark).
    pub fn mark(&mut self, cb: vk::CommandBuffer, label: &str) {
        if !self.enabled || self.labels.len() as u32 + 1 >= self.capacity {
            return;
        }
        self.labels.push(label.to_string());
        unsafe {
            self.device.cmd_write_timestamp(
                cb,
                vk::PipelineStageFlags::BOTTOM_OF_PIPE,
                self.pool,
                self.labels.len() as u32,
            )
        };
    }

    /// (label, milliseconds) for each marked pass, after the batch completed.
    pub fn results(&self) -> Result<Vec<(String, f64)>> {
        if !self.enabled || self.labels.is_empty() {
            return Ok(Vec::new());
        }
        let n = self.labels.len() + 1;
        let mut ts = vec![0u64; n];
        unsafe {
            self.device.get_query_pool_results(
                self.pool,
                0,
                &mut ts,
                vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT,
            )
        }
        .map_err(|e| Error::Gpu(format!("timestamp results: {e}")))?;
        Ok(self
            .labels
            .iter()
            .enumerate()
            .map(|(i, l)| {
                (
                    l.clone(),
                    ts[i + 1].saturating_sub(ts[i]) as f64 * self.period_ns * 1e-6,
                )
            })
            .collect())
    }
}

impl Drop for Timer {
    fn drop(&mut self) {
        if self.enabled {
            unsafe { self.device.destroy_query_pool(self.pool, None) };
        }
    }
}
