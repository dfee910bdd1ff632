"""The CANopen side: the generic CiA 402 protocol (:mod:`~vine_plan.exec.canopen.cia402`), the drive
profile interface and its registry (:mod:`~vine_plan.exec.canopen.profile`), one module per vendor
(:mod:`~vine_plan.exec.canopen.epos2`), the backend that streams to the drives
(:mod:`~vine_plan.exec.canopen.backend`, with :mod:`~vine_plan.exec.canopen.setup` and
:mod:`~vine_plan.exec.canopen.stop`), and the host-side streaming records
(:mod:`~vine_plan.exec.canopen.pvt`, :mod:`~vine_plan.exec.canopen.streaming`)."""
