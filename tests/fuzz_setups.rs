//! Property-based fuzzing of the IK and Scale setup readers: mutations of
//! valid setups must give Ok or an Err naming the file — never a panic.

mod common;

use odah::kinematics::ik::IkSetup;
use odah::kinematics::scale::setup::ScaleSetup;
use proptest::prelude::*;
use std::path::Path;

const IK: &str = r#"<?xml version="1.0"?><OpenSimDocument Version="30000"><InverseKinematicsTool name="w">
<model_file>m.osim</model_file><constraint_weight>Inf</constraint_weight><accuracy>1e-05</accuracy>
<IKTaskSet><objects><IKMarkerTask name="A"><apply>true</apply><weight>5</weight></IKMarkerTask>
<IKCoordinateTask name="c"><apply>true</apply><weight>1</weight><value_type>manual_value</value_type><value>0.2</value></IKCoordinateTask>
</objects><groups /></IKTaskSet><marker_file>t.trc</marker_file><time_range> 0 2.37</time_range>
<report_errors>true</report_errors><output_motion_file>o.mot</output_motion_file></InverseKinematicsTool></OpenSimDocument>"#;

const SCALE: &str = r#"<?xml version="1.0"?><OpenSimDocument Version="30000"><ScaleTool name="s"><mass>85</mass>
<GenericModelMaker><model_file>g.osim</model_file><marker_set_file>ms.xml</marker_set_file></GenericModelMaker>
<ModelScaler><apply>true</apply><scaling_order> manualScale measurements</scaling_order>
<MeasurementSet><objects><Measurement name="P"><apply>true</apply><MarkerPairSet><objects><MarkerPair><markers> A B</markers></MarkerPair></objects></MarkerPairSet>
<BodyScaleSet><objects><BodyScale name="pelvis"><axes> X Y</axes></BodyScale></objects></BodyScaleSet></Measurement></objects></MeasurementSet>
<ScaleSet><objects><Scale><scales> 1 2 3</scales><segment>femur_r</segment><apply>true</apply></Scale></objects></ScaleSet>
<marker_file>s.trc</marker_file><time_range> 0 0.3</time_range><preserve_mass_distribution>true</preserve_mass_distribution></ModelScaler>
<MarkerPlacer><apply>true</apply><IKTaskSet><objects><IKMarkerTask name="A"><apply>true</apply><weight>5</weight></IKMarkerTask></objects></IKTaskSet>
<marker_file>s.trc</marker_file><time_range> 0 0.1</time_range><max_marker_movement>-1</max_marker_movement></MarkerPlacer></ScaleTool></OpenSimDocument>"#;

fn mutate(base: &str, ops: &[(u8, usize, usize, String)]) -> String {
    let mut s: Vec<char> = base.chars().collect();
    for (kind, pos, len, text) in ops {
        if s.is_empty() {
            s.extend(text.chars());
            continue;
        }
        let p = pos % s.len();
        let end = (p + len % 32).min(s.len());
        match kind % 3 {
            0 => {
                s.drain(p..end);
            }
            1 => {
                let r: Vec<char> = text.chars().collect();
                s.splice(p..p, r);
            }
            _ => {
                let r: Vec<char> = text.chars().collect();
                s.splice(p..end, r);
            }
        }
    }
    s.into_iter().collect()
}

fn ops() -> impl Strategy<Value = Vec<(u8, usize, usize, String)>> {
    prop::collection::vec(
        (
            any::<u8>(),
            any::<usize>(),
            any::<usize>(),
            prop::sample::select(vec![
                "<".to_string(),
                ">".into(),
                "nan".into(),
                "-1".into(),
                "Inf".into(),
                "</objects>".into(),
                " X Q".into(),
                "<apply>maybe</apply>".into(),
                "1e999".into(),
                "\u{0}".into(),
            ]),
        ),
        1..6,
    )
}

/// 400 cases, times ODAH_FUZZ_SCALE for a long run outside CI.
fn cases() -> u32 {
    let scale: u32 = std::env::var("ODAH_FUZZ_SCALE")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    400u32.saturating_mul(scale.max(1))
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: cases(),
        rng_seed: common::fuzz_seed(),
        ..ProptestConfig::default()
    })]

    #[test]
    fn ik_setup_never_panics(o in ops()) {
        let text = mutate(IK, &o);
        if let Err(e) = IkSetup::parse(&text, Path::new("fuzz_ik.xml")) {
            prop_assert!(e.to_string().contains("fuzz_ik.xml"), "{}", e);
        }
    }

    #[test]
    fn scale_setup_never_panics(o in ops()) {
        let text = mutate(SCALE, &o);
        if let Err(e) = ScaleSetup::parse(&text, Path::new("fuzz_scale.xml")) {
            prop_assert!(e.to_string().contains("fuzz_scale.xml"), "{}", e);
        }
    }
}

#[test]
fn valid_setups_read() {
    let s = IkSetup::parse(IK, Path::new("/x/ik.xml")).unwrap();
    assert_eq!(s.tasks.markers.len(), 1);
    let s = ScaleSetup::parse(SCALE, Path::new("/x/s.xml")).unwrap();
    let sc = s.scaler.unwrap();
    assert_eq!(sc.measurements[0].bodies[0].1, vec![0, 1]);
    assert_eq!(sc.manual[0].scales, [1.0, 2.0, 3.0]);
    assert_eq!(sc.order, ["manualScale", "measurements"]);
    assert!(s.placer.unwrap().apply);
}
