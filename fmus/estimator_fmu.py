"""FMU shim: the estimator subsystem (EKF/UKF estimator of speed, slip, sinkage and accelerometer bias (filterpy);
the sinkage IMM takes the measured cushion pressure p_cushion_meas [Pa] as an input, sinkage_model 2, and
with sinkage_model 3 the controller's fan_speed_cmd [rad/s] for the plenum's flow balance)."""
from heactv.fmus._slave import SubsystemSlave
from heactv.components.estimator import Estimator


class HeactvEstimator(SubsystemSlave):
    model_class = Estimator
    description = ("EKF/UKF estimator of speed, slip, sinkage and accelerometer bias (filterpy); IMM sinkage "
                   "driven by the measured cushion pressure, optionally with the plenum's flow balance "
                   "(sinkage_model 3: connect fan_speed_cmd)")
