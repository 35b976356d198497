# Runs COMMAND (a ;-list) and fails unless it exits with EXIT and, when
# OUTPUT_MATCH is set, prints something matching it (stdout or stderr).
#   cmake -DCOMMAND="prog;--flag" -DEXIT=2 [-DOUTPUT_MATCH=regex] -P expect_exit.cmake
execute_process(COMMAND ${COMMAND} RESULT_VARIABLE code OUTPUT_VARIABLE out ERROR_VARIABLE err)
if(NOT code STREQUAL "${EXIT}")
  message(FATAL_ERROR "${COMMAND}: exit status ${code}, expected ${EXIT}\n${out}${err}")
endif()
if(DEFINED OUTPUT_MATCH AND NOT "${out}${err}" MATCHES "${OUTPUT_MATCH}")
  message(FATAL_ERROR "${COMMAND}: output does not match '${OUTPUT_MATCH}':\n${out}${err}")
endif()
