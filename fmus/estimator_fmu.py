"""FMU shim: the estimator subsystem (EKF/UKF estimator of speed, slip, sinkage and accelerometer bias (filterpy);
the sinkage IMM takes the measured cushion pressure p_cushion_meas [Pa] as an input, sinkage_model 2)."""
from heactv.fmus._slave import SubsystemSlave
from heactv.components.estimator import Estimator


class HeactvEstimator(SubsystemSlave):
    model_class = Estimator
    description = ("EKF/UKF estimator of speed, slip, sinkage and accelerometer bias (filterpy); IMM sinkage "
                   "driven by the measured cushion pressure")
