"""The SITL mock as a vehicle: protocol servers, spoken to by raw pymavlink, MAVProxy, MAVSDK."""
