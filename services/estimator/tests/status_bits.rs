//! The filter's step flags reach `StateEstimate::status` unchanged: the two definitions must agree.

use kinefuse_estimator::StepStatus;
use kinefuse_msgs::estimate_status as e;

#[test]
fn step_status_bits_equal_the_message_bits() {
    for (step, msg) in [
        (StepStatus::PREDICT_ONLY, e::PREDICT_ONLY),
        (StepStatus::DROPPED_NON_FINITE, e::DROPPED_NON_FINITE),
        (StepStatus::UPDATE_SKIPPED, e::UPDATE_SKIPPED),
        (StepStatus::CONVERGED_EARLY, e::CONVERGED_EARLY),
        (StepStatus::GATED, e::GATED),
        (StepStatus::COVARIANCE_REPAIRED, e::COVARIANCE_REPAIRED),
        (StepStatus::LIMIT_CLAMPED, e::LIMIT_CLAMPED),
        (StepStatus::RESET, e::RESET),
        (StepStatus::STEP_SHORTENED, e::STEP_SHORTENED),
    ] {
        assert_eq!(step, msg);
        // Filter bits stay below the pipeline's (16 and up).
        assert!(step < 1 << 16);
    }
}
