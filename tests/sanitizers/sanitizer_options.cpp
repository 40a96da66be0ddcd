// Linked into the sanitizer builds' test and fuzz binaries (SASL_SANITIZE, SASL_FUZZ): the
// sanitizers' default options, so that running a binary by hand, through CTest (and its test
// discovery at build time) or through tools/run_fuzzers.sh behaves the same. ASAN_OPTIONS,
// UBSAN_OPTIONS and LSAN_OPTIONS in the environment still add to and override these.
// SASL_LSAN_SUPPRESSIONS is the committed suppressions file (tests/sanitizers/lsan.supp): reports
// from third-party libraries only, each with the reason.

extern "C" {

const char* __asan_default_options() {
  // Leaks are checked at exit (LeakSanitizer); abort_on_error off keeps the exit code 1 readable.
  return "detect_leaks=1:strict_string_checks=1:detect_stack_use_after_return=1:check_initialization_order=1";
}

const char* __ubsan_default_options() { return "print_stacktrace=1:halt_on_error=1"; }

const char* __lsan_default_options() { return "suppressions=" SASL_LSAN_SUPPRESSIONS ":print_suppressions=0"; }

}  // extern "C"
