// A TCP port free on 127.0.0.1: for the launcher's rendezvous (`train --nproc`) and the tests'
// servers (ROS masters, DDS-free peers, data-parallel ranks).
#pragma once

namespace crossgait::util {

// A port nothing listens on now (the kernel's pick); std::runtime_error with the system's reason
// if no socket can be bound.
int free_loopback_port();

}  // namespace crossgait::util
