"""FMU shim: the estimator subsystem (EKF/UKF estimator of speed, slip, sinkage and accelerometer bias (filterpy))."""
from heactv.fmus._slave import SubsystemSlave
from heactv.components.estimator import Estimator


class HeactvEstimator(SubsystemSlave):
    model_class = Estimator
    description = "EKF/UKF estimator of speed, slip, sinkage and accelerometer bias (filterpy)"
