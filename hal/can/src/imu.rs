//! IMU sources for [`CanHal`](super::CanHal): MIT-mode actuators carry no IMU.

use dribble_hal::handoff::{LatestReader, LatestWriter, latest};
use dribble_hal::types::ImuSample;
use dribble_hal_lcm::{
    LcmError, LcmMessage, LcmSocket, LcmUrl, ReassemblyConfig, ReceiverThread, StateEstimator,
};

/// Where the body IMU comes from.
pub trait ImuSource {
    /// The latest sample and its stamp in the HAL clock, ns; `None` before the first one.
    /// Must not block.
    fn latest(&mut self) -> Option<(ImuSample, u64)>;
}

/// An IMU source fed from another thread or an in-process producer (an IMU driver thread, the
/// simulator) through a wait-free hand-over.
pub struct LatestImuSource(LatestReader<Option<(ImuSample, u64)>>);

/// A connected (producer, source) pair: publish `Some((sample, stamp_ns))` on the writer.
pub fn latest_imu() -> (LatestWriter<Option<(ImuSample, u64)>>, LatestImuSource) {
    let (w, r) = latest(None);
    (w, LatestImuSource(r))
}

impl ImuSource for LatestImuSource {
    fn latest(&mut self) -> Option<(ImuSample, u64)> {
        self.0.read().0
    }
}

/// The IMU as published over LCM in a `state_estimator_lcmt` (quaternion, gyro,
/// accelerometer), stamped with its receive time: the deployment choice when an IMU driver
/// process (or a walk-these-ways style bridge) publishes `state_estimator_data`.
pub struct LcmImuSource {
    latest: LatestImuSource,
    receiver: ReceiverThread,
}

impl LcmImuSource {
    /// Subscribe to `channel` on `url` with a receive thread of its own.
    pub fn subscribe(url: &LcmUrl, channel: &str) -> Result<Self, LcmError> {
        let socket = LcmSocket::open(url)?;
        let (mut writer, latest) = latest_imu();
        let channel = channel.to_owned();
        let receiver = ReceiverThread::spawn(
            "lcm-imu",
            socket.receiver()?,
            socket.peers().clone(),
            ReassemblyConfig {
                slots: 1,
                max_message_len: 4096,
            },
            move |name, payload, received_ns| {
                if name != channel {
                    return true;
                }
                let Ok(m) = StateEstimator::decode(payload) else {
                    return false;
                };
                let sample = ImuSample {
                    quaternion_wxyz: m.quat_wxyz.map(f64::from),
                    gyro_rad_s: m.omega_body_rad_s.map(f64::from),
                    accel_m_s2: m.a_body_m_s2.map(f64::from),
                };
                writer.publish(Some((sample, received_ns)));
                true
            },
        )?;
        Ok(Self { latest, receiver })
    }

    /// Messages that did not decode, so far.
    pub fn malformed(&self) -> u64 {
        self.receiver
            .counters()
            .malformed
            .load(std::sync::atomic::Ordering::Relaxed)
    }
}

impl ImuSource for LcmImuSource {
    fn latest(&mut self) -> Option<(ImuSample, u64)> {
        self.latest.latest()
    }
}
