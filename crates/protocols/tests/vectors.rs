//! Every test vector of PROTOCOLS.md for Xbus, VectorNav, MPU6050 text and Xsens CAN, value by value.

mod common;
use common::*;

use kinefuse_protocols::can::candump;
use kinefuse_protocols::can::xsens::XsensCanAssembler;
use kinefuse_protocols::text::{TextConfig, parse_line};
use kinefuse_protocols::{DeviceTime, vectornav, xbus};

#[test]
fn xbus_real_mti300_packet() {
    let bytes = hex(XBUS_VECTOR);
    let (f, n) = xbus::parse_frame(&bytes).expect("valid frame");
    assert_eq!((n, f.bid, f.mid, f.payload.len()), (bytes.len(), 0xFF, 0x36, 0x26));
    let d = xbus::decode_mtdata2(f.payload).expect("valid MTData2");
    assert_eq!(d.frame.counter, Some(18050));
    assert_eq!(d.frame.device_time, Some(DeviceTime::XsensFine10kHz(29_686_846)));
    close(d.frame.quaternion_wxyz, [0.944556, -0.323088, 0.013747, -0.056913], 1e-6);
    assert_eq!(d.frame.status, Some(0x0040_0003));
    assert_eq!((d.frame.gyro_radps, d.frame.specific_force_mps2), (None, None));
}

#[test]
fn xbus_command_vectors() {
    assert_eq!(xbus::go_to_config(), hex("FAFF3000D1"));
    assert_eq!(xbus::go_to_measurement(), hex("FAFF1000F1"));
    let ack_bytes = hex("FAFF3100D0");
    let (ack, _) = xbus::parse_frame(&ack_bytes).expect("ack parses");
    assert_eq!(ack.mid, 0x31);
}

#[test]
fn vectornav_vector() {
    let bytes = hex(VN_VECTOR);
    assert_eq!(vectornav::crc16_xmodem(&bytes[1..bytes.len() - 2]), 0x4955);
    assert_eq!(vectornav::crc16_xmodem(&bytes[1..]), 0);
    let (f, n) = vectornav::parse_frame(&bytes).expect("valid frame");
    assert_eq!((n, f.groups, f.masks[0]), (bytes.len(), 0x01, 0x0121));
    let s = vectornav::decode(&f);
    assert_eq!(s.device_time, Some(DeviceTime::StartupNs(1_000_000_000)));
    close(s.gyro_radps, [0.01, -0.02, 0.03], 1e-7);
    close(s.specific_force_mps2, [0.1, -0.2, -9.81], 1e-6);
    assert_eq!(s.quaternion_wxyz, None);
}

#[test]
fn vectornav_quaternion_is_reordered_to_w_first() {
    let payload: Vec<u8> = [0.1f32, 0.2, 0.3, 0.9].iter().flat_map(|v| v.to_le_bytes()).collect();
    let frame = vectornav::build_frame(0x01, &[0x0010], &payload);
    let (f, _) = vectornav::parse_frame(&frame).expect("valid");
    close(vectornav::decode(&f).quaternion_wxyz, [0.9, 0.1, 0.2, 0.3], 1e-7);
}

#[test]
fn mpu6050_i2cdevlib_line() {
    let f = parse_line(&TextConfig::default(), "a/g:\t-1788\t-512\t15148\t-263\t212\t-183\r\n", 1)
        .expect("parses")
        .expect("a frame");
    let g = 9.80665;
    close(f.specific_force_mps2, [-0.109 * g, -0.031 * g, 0.925 * g], 0.0006 * g);
    close(f.specific_force_mps2, [-1788.0 / 16384.0 * g, -512.0 / 16384.0 * g, 15148.0 / 16384.0 * g], 1e-12);
    let dps = std::f64::consts::PI / 180.0;
    close(f.gyro_radps, [-263.0 / 131.0 * dps, 212.0 / 131.0 * dps, -183.0 / 131.0 * dps], 1e-12);
}

#[test]
fn xsens_can_frames() {
    let log = "(1.000000) can0 005#01C4FC3E\n(1.000100) can0 034#FFECFFD509D2\n(1.000200) can0 032#FFFDFFFE0004\n";
    let mut asm = XsensCanAssembler::xsens_default().expect("shipped DBC parses");
    let mut out = Vec::new();
    for r in candump::parse_log(log) {
        out.extend(asm.push(&r.expect("valid line")));
    }
    out.extend(asm.finish());
    assert_eq!(out.len(), 1);
    let s = &out[0];
    assert_eq!(s.host_time_us, 1_000_000);
    assert_eq!(s.frame.device_time, Some(DeviceTime::XsensFine10kHz(29_686_846)));
    close(s.frame.specific_force_mps2, [-0.078125, -0.16796875, 9.8203125], 0.0);
    close(s.frame.gyro_radps, [-3.0 / 512.0, -2.0 / 512.0, 4.0 / 512.0], 0.0);
    close(s.frame.gyro_radps, [-0.0059, -0.0039, 0.0078], 1e-4);
}

#[test]
fn xsens_can_quaternion_and_status() {
    let log = "(2.0) can0 005#00000001\n(2.0) can0 021#7FFF000000008000\n(2.0) can0 011#00400003\n";
    let mut asm = XsensCanAssembler::xsens_default().expect("shipped DBC parses");
    let mut out: Vec<_> = candump::parse_log(log).filter_map(|r| asm.push(&r.expect("valid"))).collect();
    out.extend(asm.finish());
    close(out[0].frame.quaternion_wxyz, [32767.0 / 32768.0, 0.0, 0.0, -1.0], 0.0);
    assert_eq!(out[0].frame.status, Some(0x0040_0003));
}
