#pragma once
#define SASL_VERSION "0.1.0"
