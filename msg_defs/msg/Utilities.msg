# The level-2 social-compatibility utilities F of one ego action (paper eq. thetaF).
float64 r_si                    # self-interest: ego functional reward, expected over responses
float64 r_pride                 # pride, eq. sc pride [-]
float64 r_inquiry               # inquiry, eq. sc inqui [nats]
float64 r_benef                 # beneficence: object functional reward, expected [-]
