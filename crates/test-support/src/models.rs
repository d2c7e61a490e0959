//! Small models written inline by the tests (the bundled ones are under [`crate::paths::tcma_model`]).

/// A 1-DoF slider: a `mass_kg` cart on a prismatic joint `x` along the x axis of `base`, limits
/// `lower_m..upper_m` (diagonal inertia 0.1 kg m²). With gravity along −z its dynamics are `q̈ = τ / m`, a
/// linear system.
pub fn slider_urdf(mass_kg: f64, lower_m: f64, upper_m: f64) -> String {
    format!(
        r#"<robot name="slider">
  <link name="base"/>
  <link name="cart"><inertial><origin xyz="0 0 0"/><mass value="{mass_kg:?}"/>
    <inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="x" type="prismatic"><parent link="base"/><child link="cart"/><axis xyz="1 0 0"/>
    <limit lower="{lower_m:?}" upper="{upper_m:?}" effort="100" velocity="10"/></joint>
</robot>"#
    )
}

/// The `[model]` section of an estimator config for the bundled TCMA pendulum (`tcma/models/pendulum.urdf`,
/// gravity along −y as in its recordings), followed by `extra` keys of that section.
pub fn pendulum_model_section(extra: &str) -> String {
    let urdf = crate::paths::toml_path(&crate::data("tcma/models/pendulum.urdf"));
    format!("[model]\nurdf = {urdf}\ngravity-mps2 = [0.0, -9.81, 0.0]\n{extra}\n")
}
