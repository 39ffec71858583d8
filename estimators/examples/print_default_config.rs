//! Print the default `[ball_estimator]` configuration as TOML, as a starting point for a
//! runtime configuration file: `cargo run -p dribble-estimators --example print_default_config`.

fn main() {
    let config = dribble_estimators::BallEstimatorConfig::default();
    match toml::to_string(&config) {
        Ok(text) => print!("{text}"),
        Err(e) => eprintln!("cannot serialise the default configuration: {e}"),
    }
}
