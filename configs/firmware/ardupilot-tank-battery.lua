-- The sprayer's tank as a battery monitor on ArduCopter (BATT2_MONITOR 29, Scripting).
-- The level sensor's reading, in litres, arrives in SCR_USER1 (the firmware flights set
-- it over MAVLink, vehicle_mock/firmware/session.py); the tank's capacity in litres is
-- SCR_USER2. ArduPilot then streams it as BATTERY_STATUS id 1, as its fuel-level
-- monitors do: consumed in ml (as mAh), 1.0 V, remaining in percent.
local MONITOR = 1  -- BATT2, counted from 0
local PERIOD_MS = 50

local function update()
  local level_l = param:get('SCR_USER1')
  local capacity_l = param:get('SCR_USER2')
  if level_l and capacity_l and capacity_l > 0 and level_l >= 0 then
    local state = BattMonitorScript_State()
    state:healthy(true)
    state:voltage(1.0)
    state:cell_count(1)
    state:current_amps(0)
    state:consumed_mah((capacity_l - level_l) * 1000.0)
    local remaining = math.floor(100.0 * level_l / capacity_l + 0.5)
    state:capacity_remaining_pct(math.max(0, math.min(100, remaining)))
    battery:handle_scripting(MONITOR, state)
  end
  return update, PERIOD_MS
end

return update, 1000
