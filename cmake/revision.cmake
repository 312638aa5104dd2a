# Writes the version header with the source's current `git describe` (run at every build
# by the rubble_revision target, so an incremental build never reports the revision it
# was configured at). configure_file rewrites the header only when its text changes, so
# an unchanged revision recompiles nothing.
# In: SOURCE_DIR, OUTPUT, PROJECT_VERSION.
execute_process(
    COMMAND git describe --always --dirty --abbrev=12
    WORKING_DIRECTORY ${SOURCE_DIR}
    OUTPUT_VARIABLE RUBBLE_REVISION
    OUTPUT_STRIP_TRAILING_WHITESPACE
    ERROR_QUIET)
if(NOT RUBBLE_REVISION)
    set(RUBBLE_REVISION "unknown")
endif()
configure_file(${SOURCE_DIR}/engine/version.hpp.in ${OUTPUT} @ONLY)
