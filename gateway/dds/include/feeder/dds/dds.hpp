// Everything of the DDS wrapper in one include.
#pragma once

#include "feeder/dds/endpoint.hpp"
#include "feeder/dds/error.hpp"
#include "feeder/dds/participant.hpp"
#include "feeder/dds/qos.hpp"
#include "feeder/dds/take_loop.hpp"
#include "feeder/dds/topics.hpp"
